"""A scenario: everything that defines one flight, resolved, with the command-line flags that set it.

``simulate``, ``sweep``, ``fly`` and ``compare`` take the same flags, so the same words give the same flight
in-process and through the stack.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from quadftc import __version__
from quadftc.ground.mission_files import load_mission
from quadlaws.aftc import load_aftc_config
from quadlaws.controller import ControllerConfig
from quadlaws.gains import pid_presets
from quadlaws.law import LawContext, gains_as_dict
from quadlaws.reference import REFERENCE_MODES
from quadlaws.registry import canonical, get_law, law_names
from quadlaws.saturation import ActuatorLimits
from quadrotor.airframe import Airframe, load_airframe, preset_names
from quadrotor.cli_parser import naming_flag
from quadrotor.crash import CrashCriteria
from quadrotor.fault import FAULT_KINDS, Fault, fault_vector
from quadrotor.geodetic import Home
from quadrotor.mismatch import Mismatch
from quadrotor.mission import MissionItem, Schedule, schedule_from_items
from quadrotor.physics import Timing
from quadrotor.resources import missions_dir
from quadrotor.wire import STATE_SOURCES
from quadrotor.world import World
from quadrotor.world_flags import (
    add_world_arguments,
    extra_faults_from_args,
    mismatch_from_args,
    primary_fault,
    world_from_args,
)


class ScenarioError(ValueError):
    pass


def default_mission() -> Path:
    return missions_dir() / "square.plan"


@dataclass(frozen=True)
class Scenario:
    airframe: str = "paper"
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    fault: Fault = field(default_factory=Fault)
    timing: Timing = field(default_factory=Timing)
    criteria: CrashCriteria = field(default_factory=CrashCriteria)
    duration_s: float = 60.0
    mission: str = ""  # path; "" = missions/square.plan
    home: Home = field(default_factory=Home)
    state_source: str = "standard"
    world: World = field(default_factory=World)
    mismatch: Mismatch = field(default_factory=Mismatch)
    extra_faults: tuple[Fault, ...] = ()  # further faults beside ``fault`` (several motors at once)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_s) and 0.0 < self.duration_s <= 3600.0):
            raise ScenarioError(f"duration {self.duration_s!r} s is out of range; allowed (0, 3600]")
        if self.state_source not in STATE_SOURCES:
            raise ScenarioError(f"state source {self.state_source!r} is not known; allowed: {', '.join(STATE_SOURCES)}")

    @property
    def mission_path(self) -> Path:
        return Path(self.mission) if self.mission else default_mission()

    def load_airframe(self) -> Airframe:
        """The controller's nominal airframe."""
        return load_airframe(self.airframe)

    def plant_airframe(self) -> Airframe:
        """The airframe the plant flies: the nominal one unless the scenario has a model mismatch."""
        return self.mismatch.plant(self.load_airframe())

    @property
    def faults(self) -> tuple[Fault, ...]:
        return (self.fault, *self.extra_faults)

    def mission_items(self) -> list[MissionItem]:
        return list(load_mission(self.mission_path).items)

    def schedule(self) -> Schedule:
        return schedule_from_items(self.mission_items(), self.home)

    @property
    def n_steps(self) -> int:
        return round(self.duration_s * 1e6 / self.timing.period_us)

    def with_controller(self, law: str, gains: str | None = None) -> Scenario:
        """The same flight under another law; a gains file belongs to its law, so it stays only with it."""
        keep = self.controller.gains if canonical(law) == self.controller.law else None
        return replace(self, controller=replace(self.controller, law=law, gains=gains or keep))

    def with_gamma(self, gamma: float) -> Scenario:
        kind = self.fault.kind if self.fault.kind != "none" else "hard-over"
        return replace(self, fault=replace(self.fault, kind=kind, gamma=gamma))

    def settings(self) -> dict[str, Any]:
        """Every resolved parameter, for summary.json."""
        af = self.load_airframe()
        sched = self.schedule()
        law = self.controller.law_spec
        gains = gains_as_dict(law.read_gains(self.controller.gains, LawContext(af, self.controller, self.timing.dt)))
        return {
            "airframe": af.as_dict(),
            "controller": self.controller.as_dict(),
            "law": {"name": law.name, "source": law.source, "kind": "compiled" if law.compiled else "python",
                    "output": law.output, "state_size": law.n_state},
            "gains": gains,  # the chosen law's, whole
            **({"aftc": gains["aftc"]} if "aftc" in gains else {}),
            "actuator_limits": ActuatorLimits.paper(af, self.controller.filter_tau).as_dict(),
            "timing": {"control_rate_hz": self.timing.control_rate_hz, "physics_rate_hz": self.timing.physics_rate_hz,
                       "integrator": "RK4, motors held over each control period"},
            "crash_criteria": asdict(self.criteria),
            "duration_s": self.duration_s,
            "mission": str(self.mission_path),
            "schedule": {"times_s": sched.times.tolist(), "points_enu_m": sched.points.tolist(),
                         "yaw_enu_rad": sched.yaw.tolist()},
            "home": asdict(self.home),
            "state_source": self.state_source,
            "world": self.world.as_dict(),
            "mismatch": {**self.mismatch.as_dict(),
                         **({"plant_airframe_resolved": self.plant_airframe().as_dict()} if self.mismatch.active
                            else {})},
            "faults": [f.as_dict() for f in self.faults if f.active_kind != "none"],
            "version": __version__,
        }


def add_scenario_arguments(p: argparse.ArgumentParser, *, multi_controller: bool = False) -> None:
    g = p.add_argument_group("scenario")
    if multi_controller:
        g.add_argument("--controller", default="cismc,pid",
                       help=f"comma-separated list of control laws, any number: {', '.join(law_names())} or "
                            "path/to/file.py:OBJECT (quadftc laws lists them)")
    else:
        g.add_argument("--controller", default="cismc", help=f"control law: {', '.join(law_names())} or "
                       "path/to/file.py:OBJECT (quadftc laws lists them)")
    g.add_argument("--gains", default=None, metavar="FILE",
                   help="gains YAML of the chosen law (default: the law's own); with several laws, "
                        "LAW=FILE[,LAW=FILE...]")
    g.add_argument("--airframe", default="paper",
                   help=f"airframe preset ({', '.join(preset_names())}) or a YAML file")
    g.add_argument("--pid-preset", default="per-degree",
                   help=f"reading of the PID gains of Table 4 (readings #6-#8): {', '.join(pid_presets())}")
    g.add_argument("--reference", default="ramp", choices=REFERENCE_MODES,
                   help="how Table 3 moves between its points (readings #4)")
    g.add_argument("--yaw-inversion", default="desired", choices=("desired", "measured"),
                   help="yaw used to invert Eq. (4) (readings #16)")
    g.add_argument("--fault-kind", default="hard-over", choices=[k for k in FAULT_KINDS if k != "none"],
                   help="fault model (the paper's is hard-over: a lowered upper limit on the motor's w^2; the others "
                        "in docs/world.md)")
    g.add_argument("--fault-motor", type=int, default=1, help="faulty motor, 1-4")
    g.add_argument("--gamma", type=float, default=0.0, help="fault size: the motor's w^2 cap is (1-gamma)*w2max")
    g.add_argument("--fault-time", type=float, default=10.0, help="fault onset, mission seconds")
    g.add_argument("--duration", type=float, default=60.0, help="flight length, seconds")
    g.add_argument("--mission", default="", help="mission file (.plan or .waypoints); default missions/square.plan")
    g.add_argument("--home", default=None, help="home LAT,LON,ALT (default PX4 SITL's Zurich home)")
    g.add_argument("--control-rate", type=float, default=250.0, help="control rate, Hz (readings #5)")
    g.add_argument("--physics-rate", type=float, default=1000.0, help="RK4 rate, Hz (readings #5)")
    g.add_argument("--filter-tau", type=float, default=50.0, help="actuator filter bandwidth tau, 1/s (readings #3)")
    g.add_argument("--aftc-config", default=None,
                   help="parameters of the aftc law (fault detection, reconfiguration); default "
                        "configs/controllers/aftc.yaml (docs/aftc.md)")
    g.add_argument("--state-source", default="standard", choices=STATE_SOURCES,
                   help="what the controller sees: ATTITUDE+LOCAL_POSITION_NED (float32) or HIL_STATE_QUATERNION")
    g.add_argument("--max-tilt", type=float, default=90.0, help="crash when |roll| or |pitch| exceeds this, deg")
    g.add_argument("--max-position-error", type=float, default=5.0, help="crash when the position error exceeds "
                   "this, m")
    add_world_arguments(p.add_argument_group("world (docs/world.md; all off by default)"))


def controllers_from_arg(text: str) -> list[str]:
    laws = [c.strip() for c in text.split(",") if c.strip()]
    if not laws:
        raise ScenarioError(f"--controller {text!r} names no law; registered: {', '.join(law_names())}")
    for c in laws:
        try:
            get_law(c)
        except ValueError as exc:  # the flag named, as every command-line error is
            raise ScenarioError(f"--{exc}" if str(exc).startswith("controller ") else str(exc)) from None
    return laws


def gains_for(text: str | None, law: str) -> str | None:
    """The gains file ``--gains`` gives law ``law``: FILE for every law, or LAW=FILE pairs."""
    if not text:
        return None
    if "=" not in text:
        return text
    pairs = {}
    for item in text.split(","):
        name, sep, path = item.partition("=")
        if not sep or not name.strip() or not path.strip():
            raise ScenarioError(f"--gains {item!r} is not allowed; allowed: FILE or LAW=FILE[,LAW=FILE...]")
        pairs[name.strip()] = path.strip()
    return pairs.get(law)


# how the scenario's parts word an error's subject -> the flag that sets it
SCENARIO_FLAGS = {"PID preset": "--pid-preset", "fault gamma": "--gamma", "fault motor": "--fault-motor",
                  "fault onset": "--fault-time", "fault kind": "--fault-kind", "controller": "--controller",
                  "duration": "--duration", "control rate": "--control-rate", "physics rate": "--physics-rate",
                  "home": "--home", "filter bandwidth": "--filter-tau", "reference": "--reference",
                  "yaw": "--yaw-inversion", "max tilt": "--max-tilt", "max position error": "--max-position-error",
                  "state source": "--state-source", "mission": "--mission"}


def scenario_from_args(args: argparse.Namespace, law: str | None = None) -> Scenario:
    """Build and validate a scenario; every error names the bad value and what is allowed."""
    try:
        law = law or controllers_from_arg(args.controller)[0]
        if args.pid_preset not in pid_presets():
            raise ScenarioError(f"PID preset {args.pid_preset!r} is not known; allowed: {', '.join(pid_presets())}")
        fault = primary_fault(args.fault_kind, args.fault_motor, args.gamma, args.fault_time, args.fault_ramp,
                              args.fault_level)
        ctrl = ControllerConfig(law=law, pid_preset=args.pid_preset, reference=args.reference,
                                yaw_for_inversion=args.yaw_inversion, filter_tau=args.filter_tau,
                                gains=gains_for(getattr(args, "gains", None), law),
                                aftc=getattr(args, "aftc_config", None))

        if ctrl.aftc:  # --aftc-config is read by aftc only, but a bad file is refused whatever the law
            load_aftc_config(ctrl.aftc)
        sc = Scenario(airframe=args.airframe, controller=ctrl, fault=fault,
                      timing=Timing(args.control_rate, args.physics_rate),
                      criteria=CrashCriteria(args.max_tilt, args.max_position_error), duration_s=args.duration,
                      mission=args.mission, home=Home.parse(args.home) if args.home else Home(),
                      state_source=args.state_source, world=world_from_args(args),
                      mismatch=mismatch_from_args(args), extra_faults=extra_faults_from_args(args))
        fault_vector(sc.faults)
        sc.load_airframe()
        sc.world.vector(sc.timing.period_us, sc.timing.substeps, sc.plant_airframe().w2_max)

        ctrl.law_spec.read_gains(ctrl.gains, LawContext(sc.load_airframe(), ctrl, sc.timing.dt))  # errors now
        sc.schedule()
        return sc
    except ValueError as exc:
        raise ScenarioError(naming_flag(str(exc), SCENARIO_FLAGS)) from None

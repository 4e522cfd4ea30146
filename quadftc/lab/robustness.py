"""The report's robustness section: each law's RMS error and survival against turbulence level, model mismatch
(the plant's mass against the controller's) and state-estimate errors, with and without the paper's gamma = 0.15
fault. The laws are the report's (its --laws: quadftc's, registered plug-ins, path/to/file.py:OBJECT). Every cell
is a few seeded flights of the batch kernel (quadftc.lab.batch.run_scenarios); the seeds make the turbulence and
noise draws, so the same report is the same numbers."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from quadftc.lab.batch import run_scenarios
from quadftc.lab.law_colors import law_colors
from quadftc.lab.scenario import Scenario
from quadftc.lab.verdict import verdict_fields
from quadlaws.registry import label
from quadrotor.estimate import load_state_noise
from quadrotor.fault import Fault
from quadrotor.wind import TURBULENCE_LEVELS

ROBUSTNESS_GAMMA = 0.15
MASS_SCALES = (0.8, 0.9, 1.0, 1.1, 1.2, 1.3)
NOISE_LEVELS = ("none", "mocap", "px4-ekf")


@dataclass(frozen=True)
class Axis:
    name: str  # as the report says it
    flag: str  # the flag that sets it
    values: tuple[Any, ...]

    def apply(self, sc: Scenario, value: Any) -> Scenario:
        if self.flag == "turbulence":
            return replace(sc, world=replace(sc.world, wind=replace(sc.world.wind, turbulence=value)))
        if self.flag == "mass-scale":
            return replace(sc, mismatch=replace(sc.mismatch, mass_scale=value))
        return replace(sc, world=replace(sc.world, noise=load_state_noise(value)))


AXES = (Axis("turbulence (Dryden, MIL-F-8785C)", "turbulence", TURBULENCE_LEVELS),
        Axis("plant mass / nominal mass", "mass-scale", MASS_SCALES),
        Axis("state-estimate errors", "state-noise", NOISE_LEVELS))


def robustness(base: Scenario, laws: list[str], seeds: int = 3) -> dict[str, Any]:
    """{axis flag: {"values": [value as said], "laws": {law: {"nofault"|"fault": [{"survival", "rms_m", "n"}
    per value]}}}}, the laws as given (a name or a file spec)."""
    out: dict[str, Any] = {}
    for axis in AXES:
        res: dict[str, Any] = {"values": [str(v) for v in axis.values], "laws": {}}
        for law in laws:
            scs: list[Scenario] = []
            keys: list[tuple[str, int]] = []
            for case, fault in (("nofault", Fault("none")), ("fault", Fault.hard_over(1, ROBUSTNESS_GAMMA, 10.0))):
                for vi, value in enumerate(axis.values):
                    for s in range(seeds):
                        sc = axis.apply(replace(base.with_controller(law), fault=fault), value)
                        scs.append(replace(sc, world=replace(sc.world, seed=base.world.seed + s)))
                        keys.append((case, vi))
            rows = [verdict_fields(a, base.duration_s) for a in run_scenarios(scs, chunk=64)]
            cells: dict[str, list[dict[str, Any]]] = {"nofault": [], "fault": []}
            for case in cells:
                for vi in range(len(axis.values)):
                    got = [r for r, k in zip(rows, keys, strict=True) if k == (case, vi)]
                    done = [r["rms_position_error_m"] for r in got if r["completed"]]
                    cells[case].append({"survival": len(done) / len(got), "n": len(got),
                                        "rms_m": float(np.mean(done)) if done else None})
            res["laws"][law] = cells
        out[axis.flag] = res
    return out


def plot_robustness(res: dict[str, Any], fig_dir: Path) -> list[str]:
    """One figure per axis (RMS error and survival against the values, per law, with and without the fault);
    returns the file names."""
    from quadftc.lab.plots import _save, plt  # optional: matplotlib (the figures)

    names = []
    for axis in AXES:
        r = res[axis.flag]
        xs = np.arange(len(r["values"]))
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
        colors = law_colors(r["laws"])
        for law, cells in r["laws"].items():
            c = colors[law]
            name = label(law).upper()
            for case, style, said in (("nofault", "o-", "no fault"), ("fault", "s--", f"gamma {ROBUSTNESS_GAMMA}")):
                rms = [np.nan if x["rms_m"] is None else x["rms_m"] for x in cells[case]]
                a1.plot(xs, rms, style, color=c, label=f"{name}, {said}")
                a2.plot(xs, [x["survival"] for x in cells[case]], style, color=c, label=f"{name}, {said}")
        a1.set_ylabel("mean RMS position error [m]\n(completed flights)")
        a2.set_ylabel("fraction completed")
        a2.set_ylim(-0.05, 1.05)
        a2.set_xticks(xs, r["values"])
        a2.set_xlabel(axis.name)
        a1.legend(fontsize=7, ncol=2)
        for ax in (a1, a2):
            ax.grid(alpha=0.3)
        name = f"robustness-{axis.flag}.png"
        _save(fig, fig_dir / name, f"robustness: {axis.name}")
        names.append(name)
    return names


def robustness_markdown(res: dict[str, Any], base: Scenario, seeds: int, figures: list[str]) -> list[str]:
    w = base.world.wind
    lines = [
        "## Robustness: turbulence, model mismatch, state-estimate errors",
        "",
        f"Each cell: {seeds} seeded flights (seeds {base.world.seed} to {base.world.seed + seeds - 1}) of the batch "
        f"kernel, {base.duration_s:g} s, the square, mean wind {w.speed:g} m/s from {w.direction_deg:g} deg "
        "(with no mean wind the turbulence is carried at the level's W20); fault = motor 1 hard-over gamma = "
        f"{ROBUSTNESS_GAMMA} from 10 s. 'survived' = fraction completed; RMS = mean RMS position error of the "
        "completed flights. One axis varies at a time, the others at their default (docs/world.md). With Table 2's",
        "translational drag (k = 5.567e-4 N s/m) the air barely pushes the vehicle, so turbulence changes little; "
        "the mass mismatch moves the hover bound, the estimate errors feed the controllers' loops.",
        "",
    ]
    for axis, fig in zip(AXES, figures, strict=True):
        r = res[axis.flag]
        laws = list(r["laws"])
        head = " | ".join(f"{label(law).upper()} no fault | {label(law).upper()} gamma {ROBUSTNESS_GAMMA}"
                          for law in laws)
        lines += [f"### {axis.name}", "", f"| {axis.flag} | {head} |",
                  "|---|" + "---|" * (2 * len(laws))]
        for vi, v in enumerate(r["values"]):
            cells = []
            for law in laws:
                for case in ("nofault", "fault"):
                    c = r["laws"][law][case][vi]
                    rms = "—" if c["rms_m"] is None else f"{c['rms_m']:.3f} m"
                    cells.append(f"{c['survival'] * 100:.0f} % survived, {rms}")
            lines.append(f"| {v} | " + " | ".join(cells) + " |")
        lines += ["", f"![robustness {axis.flag}](figures/{fig})", ""]
    return lines

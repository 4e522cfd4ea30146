"""A campaign as tasks: chunks of flights that share everything but what the batch kernel varies vehicle by vehicle
(the faults, the world, the plant: :func:`quadftc.lab.batch.same_batch`), each flown by one call of the kernel. So
a campaign over gamma x motor x onset x seeds fills every chunk to ``chunk`` vehicles, not one chunk per cell.
A task is a plain picklable value, so the same function runs it in this process or on a Dask worker, and a
flight's row depends on nothing but its inputs (not on the chunk, the order or the engine)."""

from __future__ import annotations

import threading
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from quadftc.lab.batch import run_scenarios, same_batch
from quadftc.lab.campaign.fingerprint import code_fingerprint
from quadftc.lab.campaign.spec import Spec, build_scenario, flight_flags, sampled_values
from quadftc.lab.scenario import Scenario
from quadftc.lab.verdict import verdict_fields
from quadlaws.controller import Controller
from quadrotor.jit import thread_count

GAMMA_FLAG = "gamma"  # set on a chunk's shared scenario by Scenario.with_gamma, vehicle by vehicle

# numba's default threading layer must not run two parallel kernels at once; a Dask worker with several
# threads would.
_KERNEL_LOCK = threading.Lock()


@dataclass(frozen=True)
class Task:
    law: str
    flags: dict[str, Any]  # the scenario flags (by dest) the chunk's flights share
    flight_ids: tuple[int, ...]
    vehicle_flags: tuple[dict[str, Any], ...]  # each flight's own flags (those the batch varies per vehicle)
    # The client's code fingerprint (quadftc.lab.campaign.fingerprint), set by the dask engine: a worker with
    # other code refuses the task, so that a worker joining mid-campaign cannot give other rows.
    fingerprint: str | None = None

    @property
    def size(self) -> int:
        return len(self.flight_ids)


def vehicle_axes(spec: Spec, cols: dict[str, list[Any]]) -> set[str]:
    """The axes (by flag) whose values change only what a batch varies per vehicle, found by building the first
    flight's scenario with each of the axis's values (grid axes) or a few of its draws (sampled axes)."""
    law = cols["law"][0]
    first = flight_flags(spec, cols, 0)
    base = build_scenario(law, first)
    out = {GAMMA_FLAG}
    for axis in spec.axes:
        values = sampled_values(spec, axis)[:4].tolist() if axis.sampled else list(axis.values)
        if axis.seeds:
            values = [int(v) for v in values]
        if all(same_batch(base, build_scenario(law, {**first, axis.flag: v})) for v in values):
            out.add(axis.flag)
    return out


def make_tasks(spec: Spec, cols: dict[str, list[Any]], todo: Iterable[int], chunk: int) -> list[Task]:
    """The flights ``todo`` (ids), grouped by everything but the flags the batch varies per vehicle, cut into
    chunks of at most ``chunk`` vehicles, in flight order."""
    todo = sorted(todo)
    if not todo:
        return []
    per_vehicle = vehicle_axes(spec, cols)
    groups: dict[tuple[Any, ...], list[int]] = {}
    keys: dict[tuple[Any, ...], tuple[str, dict[str, Any]]] = {}
    own: dict[int, dict[str, Any]] = {}
    for i in todo:
        flags = flight_flags(spec, cols, i)
        own[i] = {f: flags.pop(f) for f in sorted(per_vehicle) if f in flags}
        key = (cols["law"][i], *sorted(flags.items()))
        groups.setdefault(key, []).append(i)
        keys.setdefault(key, (cols["law"][i], flags))
    tasks = []
    for key, ids in groups.items():
        law, flags = keys[key]
        for s in range(0, len(ids), chunk):
            part = ids[s:s + chunk]
            tasks.append(Task(law, flags, tuple(part), tuple(own[i] for i in part)))
    tasks.sort(key=lambda t: t.flight_ids[0])
    return tasks


def task_scenarios(task: Task) -> list[Scenario]:
    """The scenario of each of a task's flights. Flights that differ in gamma alone share one built scenario
    (building one costs about a millisecond), the gamma set by Scenario.with_gamma as the batch always did."""
    built: dict[tuple[Any, ...], Scenario] = {}
    out = []
    for vf in task.vehicle_flags:
        rest = {k: v for k, v in vf.items() if k != GAMMA_FLAG}
        key = tuple(sorted((k, tuple(v) if isinstance(v, list) else v) for k, v in rest.items()))
        if key not in built:
            built[key] = build_scenario(task.law, {**task.flags, **rest, GAMMA_FLAG: 0.0})
        out.append(built[key].with_gamma(float(vf.get(GAMMA_FLAG, task.flags.get(GAMMA_FLAG, 0.0)))))
    return out


VERDICT_COLUMNS: tuple[tuple[str, str], ...] = (
    ("completed", "bool"), ("crashed", "bool"), ("crash_time_s", "float64"), ("crash_reason", "string"),
    ("yaw_lost_time_s", "float64"), ("rms_position_error_m", "float64"), ("max_position_error_m", "float64"),
    ("max_tilt_deg", "float64"), ("final_position_error_m", "float64"), ("flown_s", "float64"),
    ("motor1_saturation", "float64"), ("motor2_saturation", "float64"), ("motor3_saturation", "float64"),
    ("motor4_saturation", "float64"), ("thrust_saturation", "float64"), ("tau_phi_saturation", "float64"),
    ("tau_theta_saturation", "float64"), ("tau_psi_saturation", "float64"),
    ("fdi_detected_motor", "int64"), ("fdi_detection_time_s", "float64"), ("fdi_gamma_estimate", "float64"),
    ("fdi_mode", "string"),
)


def _interleave(n: int, threads: int) -> np.ndarray:
    """An order of n vehicles that gives each of the kernel's threads (prange splits the range into contiguous
    blocks) a spread of the chunk: neighbours in a chunk differ in the last axes, often the fault size, and big
    faults crash early."""
    idx = np.arange(n)
    return np.concatenate([idx[k::threads] for k in range(threads)]) if threads > 1 else idx


def _threads() -> int:
    return thread_count()


def _fly(scenarios: list[Scenario]) -> tuple[list[dict[str, Any]], list[dict[str, Any] | None]]:
    """The verdict (simulate's summary fields) of each vehicle, and the law's own findings where it reports
    them (aftc: fault detection and mode)."""
    sc = scenarios[0]
    law = sc.controller.law_spec
    order = _interleave(len(scenarios), _threads())
    info = np.zeros((len(scenarios), law.n_state))
    with _KERNEL_LOCK:
        acc = run_scenarios([scenarios[k] for k in order], chunk=len(scenarios), info=info)
    back = np.empty_like(order)
    back[order] = np.arange(len(order))
    acc, info = acc[back], info[back]
    reports: list[dict[str, Any] | None] = [None] * len(scenarios)
    if law.report is not None:
        ctl = Controller(sc.load_airframe(), sc.schedule(), sc.controller, dt=sc.timing.dt)
        reports = [law.report(row, ctl.gains, ctl.ctx) for row in info]
    return [verdict_fields(a, s.duration_s) for a, s in zip(acc, scenarios, strict=True)], reports


def run_task(task: Task) -> dict[str, list[Any]]:
    """Fly a task's vehicles in one batch; the verdict columns (and flight_id) of each, in the task's order."""
    if task.fingerprint is not None and task.fingerprint != code_fingerprint():
        raise RuntimeError(f"this worker runs another quadftc (code fingerprint {code_fingerprint()}, the "
                           f"campaign's {task.fingerprint}): its rows would differ; give it the campaign's quadftc")
    verdicts, reports = _fly(task_scenarios(task))
    out: dict[str, list[Any]] = {"flight_id": list(task.flight_ids), **{c: [] for c, _ in VERDICT_COLUMNS}}
    for v, det in zip(verdicts, reports, strict=True):
        crash = v["crash"]
        out["completed"].append(v["completed"])
        out["crashed"].append(crash is not None)
        out["crash_time_s"].append(crash["time_s"] if crash else None)
        out["crash_reason"].append(crash["reason"] if crash else None)
        out["yaw_lost_time_s"].append(v["yaw_control_lost"]["time_s"] if v["yaw_control_lost"] else None)
        for c in ("rms_position_error_m", "max_position_error_m", "max_tilt_deg", "final_position_error_m",
                  "flown_s"):
            out[c].append(v[c])
        for m in range(4):
            out[f"motor{m + 1}_saturation"].append(v["motor_saturation_fraction"][m])
        for name, col in (("F", "thrust"), ("tau_phi", "tau_phi"), ("tau_theta", "tau_theta"),
                          ("tau_psi", "tau_psi")):
            out[f"{col}_saturation"].append(v["actuator_saturation_fraction"][name])
        hit = det.get("detected") if det else None  # a report in aftc's form fills the fdi columns
        out["fdi_detected_motor"].append(hit["motor"] if hit else None)
        out["fdi_detection_time_s"].append(hit["time_s"] if hit else None)
        out["fdi_gamma_estimate"].append(hit["gamma_estimate"] if hit else None)
        out["fdi_mode"].append(det.get("mode") if det else None)
    return out

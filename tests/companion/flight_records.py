"""A flight read back: the plant's record, and the same lockstep loop flown in-process without sockets, to compare
the processes' flight with bit for bit."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

from pathlib import Path
from typing import Any

import numpy as np

from quadrotor.geodetic import Home
from quadrotor.mission import MissionItem


def read_plant_record(path: Path) -> tuple[list[str], np.ndarray, np.ndarray | None]:
    """(header, one row per period flown, the closing row or None). The plant ends its record with the state after
    the last period (no command: NaN in the w2_cmd columns). After a forced disarm in the air the record goes on
    with the fall, the motors cut (every w2_cmd exactly 0) until the ground: those periods are not flown by the
    companion (above the ground, unlike a landing's rows), and the first of them, the state at the disarm, is the
    closing row."""
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    rows = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:] if ln])
    closing = None
    cmd = [header.index(f"w2_cmd_{i}") for i in range(1, 5)]
    if len(rows) and np.isnan(rows[-1, cmd[0]]):
        closing, rows = rows[-1], rows[:-1]
    cut = len(rows)
    z = header.index("z")
    while cut > 0 and (rows[cut - 1, cmd] == 0.0).all() and rows[cut - 1, z] > 0.0:  # landed rows (z = 0) stay
        cut -= 1
    if cut < len(rows):
        closing, rows = rows[cut], rows[:cut]
    if closing is not None:
        assert len(rows) == 0 or closing[0] == rows[-1, 0] + 4000
    assert not np.isnan(rows[:, header.index("w2_cmd_1")]).any()
    return header, rows, closing


def in_process_flight(n_steps: int, law: str = "cismc", source: str = "standard",
                      items: list[MissionItem] | None = None, fault: Any = None,
                      pid_preset: str = "per-degree") -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The lockstep loop without sockets: state k -> measure -> controller -> float32 controls -> physics.

    Returns (states (n, 12) at the start of each period, commanded w^2 as the plant applies them (n, 4),
    controller outputs (n, 24), the state after the last period). The controls go through float32 exactly as
    HIL_ACTUATOR_CONTROLS carries them (written out here, independently of quadrotor.wire.motor_command_into).
    """
    from quadlaws.controller import O_W2, Controller, ControllerConfig
    from quadrotor.airframe import load_airframe
    from quadrotor.mission import schedule_from_items
    from quadrotor.physics import Vehicle
    from quadrotor.wire import measure

    home = Home()
    af = load_airframe("paper")
    from companion_stack import square_items  # here: companion_stack re-exports this module's names

    sched = schedule_from_items(items or square_items(home), home)
    v = Vehicle(af) if fault is None else Vehicle(af, fault=fault)
    ctl = Controller(af, sched, ControllerConfig(law=law, pid_preset=pid_preset), dt=0.004)
    xs, w2s, outs = np.zeros((n_steps, 12)), np.zeros((n_steps, 4)), np.zeros((n_steps, 24))
    for k in range(n_steps):
        t = (k * 4000) / 1e6
        xs[k] = v.x
        out = ctl.update(t, measure(v.x, source, home))
        outs[k] = out
        w2 = np.array([float(np.float32(out[O_W2 + i] / af.w2_max)) * af.w2_max for i in range(4)])
        w2s[k] = w2
        v.step(w2)
    return xs, w2s, outs, v.x.copy()

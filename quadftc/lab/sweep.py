"""The gamma sweep: survival at every gamma of a grid, for each controller, on the batched model."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from quadftc.lab.batch import run_batch
from quadftc.lab.progress_bar import CountBar
from quadftc.lab.scenario import Scenario
from quadftc.lab.verdict import verdict_fields
from quadlaws.controller import Controller
from quadlaws.registry import label


def gamma_grid(lo: float, hi: float, resolution: float) -> np.ndarray:
    if not (0.0 <= lo <= hi <= 1.0):
        raise ValueError(f"gamma range [{lo}, {hi}] is out of range; allowed 0 <= min <= max <= 1")
    if not (0.0 < resolution <= 1.0):
        raise ValueError(f"resolution {resolution!r} is out of range; allowed (0, 1]")
    n = int(round((hi - lo) / resolution))
    return np.round(lo + resolution * np.arange(n + 1), 10)


def sweep(scenario: Scenario, laws: list[str], gammas: np.ndarray, show_progress: bool = True,
          gains: dict[str, str | None] | None = None) -> dict[str, Any]:
    """Survival against gamma for each law (``gains``: a gains file per law, else each law's own)."""
    results: dict[str, Any] = {}
    for law in laws:
        sc = scenario.with_controller(law, (gains or {}).get(law)).with_gamma(0.0)
        spec = sc.controller.law_spec
        info = np.zeros((len(gammas), spec.n_state))
        bar = CountBar(f"sweep {label(law):>5}", unit="vehicle") if show_progress else None
        acc = run_batch(sc, gammas, progress=bar, info=info)
        rows = [verdict_fields(a, sc.duration_s) for a in acc]
        completed = [r["completed"] for r in rows]
        first_crash = next((float(g) for g, ok in zip(gammas, completed, strict=True) if not ok), None)
        ok_below = [float(g) for g, ok in zip(gammas, completed, strict=True) if ok and
                    (first_crash is None or g < first_crash)]
        results[law] = {
            "max_gamma_ok": max(ok_below) if ok_below else None,
            "first_gamma_crash": first_crash,
            "max_gamma_completed_anywhere": max((float(g) for g, ok in zip(gammas, completed, strict=True) if ok),
                                                default=None),
            "monotonic": all(not completed[i + 1] or completed[i] for i in range(len(completed) - 1)),
            "gammas": [float(g) for g in gammas],
            "completed": completed,
            "crash_time_s": [r["crash"]["time_s"] if r["crash"] else None for r in rows],
            "crash_reason": [r["crash"]["reason"] if r["crash"] else None for r in rows],
            "rms_position_error_m": [r["rms_position_error_m"] for r in rows],
            "yaw_lost_time_s": [r["yaw_control_lost"]["time_s"] if r["yaw_control_lost"] else None for r in rows],
        }
        if spec.report is not None:  # the law's own findings at each gamma (aftc: fault detection and mode)
            ctl = Controller(sc.load_airframe(), sc.schedule(), sc.controller, dt=sc.timing.dt)
            results[law][spec.name] = [spec.report(row, ctl.gains, ctl.ctx) for row in info]
    return results


def over_values(parser: argparse.ArgumentParser, args: argparse.Namespace, text: str) -> tuple[str, list[str]]:
    """``FLAG=V1,V2,...`` (``--over turbulence=none,light,moderate,severe``): the flag's dest and its values, each
    checked by building its scenario; ValueError names a bad flag or value."""
    name, sep, vals = text.partition("=")
    dest = name.strip().lstrip("-").replace("-", "_")
    actions = {a.dest: a for a in parser._actions if a.option_strings}
    if not sep or dest not in actions or dest in ("controller", "gamma"):
        allowed = ", ".join(sorted(d.replace("_", "-") for d in actions if d not in ("controller", "gamma", "help")))
        raise ValueError(f"--over {text!r} is not FLAG=V1,V2,... with FLAG a scenario flag; allowed: {allowed}")
    values = [v.strip() for v in vals.split(",") if v.strip()]
    if not values:
        raise ValueError(f"--over {text!r} names no values")
    return dest, values


def with_flag(parser: argparse.ArgumentParser, args: argparse.Namespace, dest: str, value: str) -> argparse.Namespace:
    """``args`` with the flag ``dest`` set to ``value`` as its parser would take it from the command line."""
    action = next(a for a in parser._actions if a.dest == dest)
    try:
        v: Any = action.type(value) if action.type is not None else value
    except (TypeError, ValueError):
        raise ValueError(f"--over: {value!r} is not a valid --{dest.replace('_', '-')}") from None
    if action.choices is not None and v not in action.choices:
        raise ValueError(f"--over: --{dest.replace('_', '-')} {value!r} is not allowed; allowed: "
                         f"{', '.join(map(str, action.choices))}")
    ns = argparse.Namespace(**vars(args))
    setattr(ns, dest, v)
    return ns

"""Figures for docs/aftc.md: motor w^2, yaw rate, tilt and position of aftc flights (``python -m
quadftc.lab.aftc_figures OUT_DIR``), to show where relaxed yaw holds and why it falls short."""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from quadftc.lab.scenario import Scenario
from quadftc.lab.simulate import simulate
from quadlaws.controller import ControllerConfig
from quadrotor.fault import Fault

CASES = (("physical", 0.9, 60.0), ("physical", 0.985, 60.0), ("physical", 0.99, 60.0), ("paper", 0.6, 12.0))


def plot_case(airframe: str, gamma: float, duration: float, path: Path) -> dict:
    sc = Scenario(airframe=airframe, controller=ControllerConfig(law="aftc"), duration_s=duration,
                  fault=Fault.hard_over(1, gamma, 10.0))
    r = simulate(sc)
    d, s = r.data, r.summary
    ok = np.isfinite(d.w2_cmd[:, 0])
    t = d.t[ok]
    fig, ax = plt.subplots(4, 1, figsize=(10, 10), sharex=True)
    for i in range(4):
        ax[0].plot(t, d.w2[ok, i], lw=0.8, label=f"w{i + 1}^2 applied")
    ax[0].plot(t, d.w2_cap[ok, 0], "k:", lw=0.8, label="motor 1 cap (plant)")
    ax[0].set_ylabel("w^2")
    ax[0].legend(fontsize=7, ncol=5)
    ax[1].plot(t, d.x[ok, 5], lw=0.8)
    ax[1].set_ylabel("yaw rate [rad/s]")
    ax[2].plot(t, np.degrees(d.x[ok, 0]), lw=0.6, label="phi")
    ax[2].plot(t, np.degrees(d.x[ok, 2]), lw=0.6, label="theta")
    ax[2].set_ylabel("tilt [deg]")
    ax[2].legend(fontsize=7)
    for j, (k, name) in enumerate(((6, "x"), (8, "y"), (10, "z"))):
        c = f"C{j}"
        ax[3].plot(t, d.x[ok, k], color=c, lw=0.9, label=name)
        ax[3].plot(t, d.ref[ok, j], color=c, ls="--", lw=0.7)
    ax[3].set_ylabel("position [m] (ref dashed)")
    ax[3].set_xlabel("t [s]")
    ax[3].legend(fontsize=7)
    det = s["aftc"]["detected"]
    verdict = (f"completed, RMS {s['rms_position_error_m']:.3f} m" if s["completed"]
               else f"crashed at {s['crash']['time_s']:.2f} s ({s['crash']['reason']})")
    detected = (f"detected motor {det['motor']} at {det['time_s']:.3f} s, gamma est. {det['gamma_estimate']:.3f}, "
                f"{s['aftc']['mode']}" if det else "no detection")
    fig.suptitle(f"AFTC, airframe {airframe}, motor 1 gamma = {gamma:g} from 10 s: {verdict}\n{detected}",
                 fontsize=10)
    for a in ax:
        a.axvline(10.0, color="k", ls=":", lw=0.8)
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return s


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    out = Path(argv[0] if argv else "docs/figures")
    out.mkdir(parents=True, exist_ok=True)
    for airframe, gamma, duration in CASES:
        path = out / f"aftc-{airframe}-g{gamma:g}.png"
        s = plot_case(airframe, gamma, duration, path)
        print(f"{path}: completed={s['completed']} rms={s['rms_position_error_m']:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

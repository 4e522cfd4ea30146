"""Speed of the in-process lab: one vehicle (simulated seconds per wall second) and a batch of vehicles
(vehicle-steps per second, a vehicle-step being one 1 kHz physics step of one vehicle with its share of control),
each beside a baseline measured in the same run: a plain numpy implementation of the same model (vectorised over
the batch, RK4, hover motors, no controller), the reference point the README's speed table quotes.

    .venv/bin/python benchmarks/bench_core.py [--batch 1024] [--seconds 60]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from quadftc.lab.batch import run_batch
from quadftc.lab.scenario import Scenario
from quadftc.lab.simulate import simulate
from quadlaws.controller import ControllerConfig
from quadrotor.airframe import load_airframe
from quadrotor.estimate import load_state_noise
from quadrotor.mixer import mixer_matrix
from quadrotor.wind import Wind
from quadrotor.world import World


def numpy_baseline(n: int, steps: int) -> float:
    """Plain numpy RK4 of Eq. (1) for n vehicles at hover motors; returns vehicle-steps per second."""
    af = load_airframe("paper")
    u = mixer_matrix(af) @ np.full(4, af.hover_w2)
    x = np.zeros((n, 12))
    x[:, 10] = 2.0
    h = 1e-3

    def f(s: np.ndarray) -> np.ndarray:
        d = np.empty_like(s)
        d[:, 0], d[:, 2], d[:, 4] = s[:, 1], s[:, 3], s[:, 5]
        d[:, 1] = (af.Iy - af.Iz) / af.Ix * s[:, 3] * s[:, 5] - af.kfax / af.Ix * s[:, 1] ** 2 + u[1] / af.Ix
        d[:, 3] = (af.Iz - af.Ix) / af.Iy * s[:, 1] * s[:, 5] - af.kfay / af.Iy * s[:, 3] ** 2 + u[2] / af.Iy
        d[:, 5] = -af.kfaz / af.Iz * s[:, 5] ** 2 + u[3] / af.Iz
        cf, sf, ct, st = np.cos(s[:, 0]), np.sin(s[:, 0]), np.cos(s[:, 2]), np.sin(s[:, 2])
        cp, sp = np.cos(s[:, 4]), np.sin(s[:, 4])
        d[:, 6], d[:, 8], d[:, 10] = s[:, 7], s[:, 9], s[:, 11]
        d[:, 7] = -af.kx / af.m * s[:, 7] + (cf * st * cp + sf * sp) * u[0] / af.m
        d[:, 9] = -af.ky / af.m * s[:, 9] + (cf * st * sp - sf * cp) * u[0] / af.m
        d[:, 11] = -af.kz / af.m * s[:, 11] - af.g + cf * ct * u[0] / af.m
        return d

    t0 = time.perf_counter()
    for _ in range(steps):
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return n * steps / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--repeat", type=int, default=3,
                    help="runs of each measurement; the best is the figure (this VM's neighbours add noise) [3]")
    a = ap.parse_args()
    sc = Scenario(controller=ControllerConfig(law="cismc"), duration_s=a.seconds)
    simulate(Scenario(duration_s=0.1))  # compile / load the cache outside the timing
    run_batch(Scenario(duration_s=0.1), np.zeros(2))

    base1 = numpy_baseline(1, 5000)
    walls = []
    for _ in range(a.repeat):
        t0 = time.perf_counter()
        r = simulate(sc, record=True)
        walls.append(time.perf_counter() - t0)
    wall = min(walls)
    rtf = a.seconds / wall
    print(f"one vehicle, CISMC, square, {a.seconds:g} s (with recording): {wall:.3f} s wall = {rtf:.0f}x real time "
          f"({'completed' if r.summary['completed'] else 'crashed'})")
    print(f"  baseline numpy RK4, one vehicle, physics only: {base1 / 1000:.1f}x real time  -> ratio "
          f"{rtf / (base1 / 1000):.1f}")

    # gammas below the hover bound under the ramp reading: every flight runs its full length
    gammas = np.linspace(0.0, 0.45, a.batch)
    walls = []
    for _ in range(a.repeat):
        t0 = time.perf_counter()
        acc = run_batch(sc, gammas, chunk=max(64, a.batch // 8))
        walls.append(time.perf_counter() - t0)
    wall = min(walls)
    steps = a.batch * sc.n_steps * sc.timing.substeps
    print(f"batch of {a.batch}, CISMC, {a.seconds:g} s each: {wall:.2f} s wall = {steps / wall / 1e6:.2f} M "
          f"vehicle-steps/s, best of {a.repeat} (median {steps / np.median(walls) / 1e6:.2f} M; all "
          f"{int((acc[:, 5] == 0).sum())} completed)")
    base = numpy_baseline(a.batch, 2000)
    print(f"  baseline numpy RK4 batch of {a.batch}, physics only: {base / 1e6:.2f} M vehicle-steps/s  -> ratio "
          f"{steps / wall / base:.1f}")

    # The cost of realism (docs/world.md): the same batch in a world with a mean wind, severe Dryden turbulence and
    # the px4-ekf state-estimate errors, beside the same batch without, interleaved so that both see the same load.
    world = World(seed=1, wind=Wind(speed=5.0, direction_deg=270.0, turbulence="severe"),
                  noise=load_state_noise("px4-ekf"))
    windy = replace(sc, world=world)
    run_batch(replace(windy, duration_s=0.1), np.zeros(2))
    off, on, cpu_off, cpu_on = [], [], [], []
    for _ in range(a.repeat):
        for target, cpu, s_ in ((off, cpu_off, sc), (on, cpu_on, windy)):
            t0, c0 = time.perf_counter(), time.process_time()
            run_batch(s_, gammas, chunk=max(64, a.batch // 8))
            target.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
    r_off, r_on = steps / min(off) / 1e6, steps / min(on) / 1e6
    print(f"world off vs on (mean wind 5 m/s, severe turbulence, px4-ekf state noise), batch of {a.batch}: "
          f"{r_off:.2f} vs {r_on:.2f} M vehicle-steps/s, best of {a.repeat}: realism costs "
          f"{(1 - r_on / r_off) * 100:.0f} % (medians {steps / np.median(off) / 1e6:.2f} vs "
          f"{steps / np.median(on) / 1e6:.2f})")
    # CPU seconds of all threads: the work itself, less moved by what else runs on the machine than the wall clock
    print(f"  CPU time, best of {a.repeat}: {min(cpu_off):.2f} vs {min(cpu_on):.2f} s = realism costs "
          f"{(min(cpu_on) / min(cpu_off) - 1) * 100:.0f} % of the work")


if __name__ == "__main__":
    main()

"""The batch sweep of bench_core.py (CISMC, square, gammas 0-0.45: every flight runs its full length) timed on
several source trees of quadftc in the same run, rounds interleaved so that every tree sees the same load: a
before/after measurement of a change to the kernels. Each tree is a directory (a worktree, or a ``git archive``
of a commit) put first on PYTHONPATH of a child process in this venv; each round starts one child per tree, which
loads its kernels (untimed) and then times one batch, wall and CPU seconds (all threads). Prints, per tree and
law, the median and the spread (min-max) of both, and each tree's medians as a ratio of the first tree's.

    git archive f6ed3b6 | (mkdir -p /tmp/before && tar -x -C /tmp/before)
    .venv/bin/python benchmarks/bench_trees.py /tmp/before . [--batch 256] [--seconds 20] [--rounds 7]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

CHILD = r"""
import json, sys, time
import numpy as np
import companion
from quadlaws.controller import ControllerConfig
from quadftc.lab.batch import run_batch
from quadftc.lab.scenario import Scenario

law, n, seconds = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
sc = Scenario(controller=ControllerConfig(law=law), duration_s=seconds)
run_batch(Scenario(controller=ControllerConfig(law=law), duration_s=0.1), np.zeros(2))  # load / compile
gammas = np.linspace(0.0, 0.45, n)
t0, c0 = time.perf_counter(), time.process_time()
acc = run_batch(sc, gammas, chunk=max(64, n // 8))
wall, cpu = time.perf_counter() - t0, time.process_time() - c0
print(json.dumps({"wall": wall, "cpu": cpu, "steps": n * sc.n_steps * sc.timing.substeps,
                  "completed": int((acc[:, 5] == 0).sum()), "source": companion.__file__}))
"""


def run_child(tree: Path, law: str, n: int, seconds: float) -> dict[str, float]:
    env = dict(os.environ, PYTHONPATH=str(tree))
    env.pop("NUMBA_CACHE_DIR", None)  # each tree keeps its own versioned kernel cache (quadrotor.jit)
    res = subprocess.run([sys.executable, "-c", CHILD, law, str(n), str(seconds)], env=env, cwd=tree,
                         capture_output=True, text=True, timeout=1800, check=False)
    if res.returncode != 0:
        raise SystemExit(f"tree {tree}: the child failed:\n{res.stderr[-2000:]}")
    out = json.loads(res.stdout.strip().splitlines()[-1])
    if not Path(out["source"]).resolve().is_relative_to(tree.resolve()):
        raise SystemExit(f"tree {tree}: the child imported companion from {out['source']}, not from the tree")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("trees", nargs="+", type=Path, help="source trees; the first is the reference of the ratios")
    ap.add_argument("--laws", default="cismc", help="comma-separated laws [cismc]")
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--rounds", type=int, default=7)
    a = ap.parse_args()
    for tree in a.trees:
        if not (tree / "companion").is_dir():
            raise SystemExit(f"{tree}: not a quadftc source tree (no companion/ in it)")
    laws = a.laws.split(",")
    for tree in a.trees:  # compile every tree's kernels before any timing
        for law in laws:
            run_child(tree, law, 2, 0.1)
    res: dict[tuple[str, str], list[dict[str, float]]] = {(str(t), law): [] for t in a.trees for law in laws}
    for r in range(a.rounds):
        for law in laws:
            # the order of the trees turns each round, so none is always first after the other's child
            order = a.trees[r % len(a.trees):] + a.trees[:r % len(a.trees)]
            for tree in order:
                res[(str(tree), law)].append(run_child(tree, law, a.batch, a.seconds))
        print(f"round {r + 1}/{a.rounds} done, load average {os.getloadavg()[0]:.2f}", file=sys.stderr, flush=True)
    print(f"batch of {a.batch} x {a.seconds:g} s, {a.rounds} rounds interleaved; load average at the end "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    for law in laws:
        ref = res[(str(a.trees[0]), law)]
        ref_wall = statistics.median(x["wall"] for x in ref)
        ref_cpu = statistics.median(x["cpu"] for x in ref)
        for tree in a.trees:
            rows = res[(str(tree), law)]
            walls = sorted(x["wall"] for x in rows)
            cpus = sorted(x["cpu"] for x in rows)
            steps = rows[0]["steps"]
            mw, mc = statistics.median(walls), statistics.median(cpus)
            print(f"{law:6s} {tree!s:40s} wall median {mw:6.3f} s [{walls[0]:.3f}-{walls[-1]:.3f}] "
                  f"= {steps / mw / 1e6:5.2f} M vehicle-steps/s, ratio {mw / ref_wall:.3f} | CPU median {mc:6.3f} s "
                  f"[{cpus[0]:.3f}-{cpus[-1]:.3f}], ratio {mc / ref_cpu:.3f} | completed {rows[0]['completed']}")


if __name__ == "__main__":
    main()

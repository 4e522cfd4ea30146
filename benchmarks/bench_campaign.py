"""The campaign engines measured side by side (issue 15's goal): the same campaign with ``--engine local`` and with
``--engine dask`` on a real Dask LocalCluster (a scheduler and N worker processes, one task thread each, the
batch kernel on one core each), alternated local/dask, dask/local over the repeats so that both see the same
load, each run the real command line in its own process. Prints every run's wall time, the medians and spread,
dask/local ratios, the vehicle-steps flown per second and whether the rows are equal.

The default is the goal's campaign: 4 laws x 201 gamma x 4 motors x 5 onset times = 16 080 flights of 60 s
(ramp reference). Smaller ones for a quick look: ``--gamma-step 0.05 --duration 20``.

    .venv/bin/python benchmarks/bench_campaign.py [--laws cismc,pid,aftc,pd] [--repeat 2] [--workers 2]

``--before TREE`` adds a third engine, ``before``: the local engine of another checkout (``git archive REV | tar -x
-C TREE``), run with ``PYTHONPATH=TREE``, in the same rotation, so that a change is measured against the code it
replaces under the same load. Each local run's CPU time (the command and its worker processes) is printed too:
on a shared machine it is the steadier figure.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pyarrow.parquet as pq
import yaml


def spec_doc(a: argparse.Namespace) -> dict:
    return {"base": {"reference": "ramp", "duration": a.duration}, "laws": a.laws.split(","),
            "axes": {"gamma": {"from": 0.0, "to": 1.0, "step": a.gamma_step}, "motor": [1, 2, 3, 4],
                     "fault_time": [float(t) for t in a.onsets.split(",")]}}


def _children_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def run(cmd: list[str], env: dict[str, str], cwd: Path) -> tuple[float, float]:
    """Wall and CPU seconds (the command and every process it waited for). ``cwd`` is not the checkout: ``python -m``
    puts the working directory first on the path, ahead of PYTHONPATH, and ``before`` would run this tree's code."""
    cpu0, t0 = _children_cpu(), time.perf_counter()
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False, cwd=cwd)
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({res.returncode}):\n{res.stderr[-3000:]}")
    return wall, _children_cpu() - cpu0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--laws", default="cismc,pid,aftc,pd")
    ap.add_argument("--gamma-step", type=float, default=0.005)
    ap.add_argument("--onsets", default="5,10,15,20,25")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--chunk", type=int, default=256)
    ap.add_argument("--keep", type=Path, default=None, help="keep the campaign directories here")
    ap.add_argument("--before", type=Path, default=None, help="also run the local engine of this source tree")
    ap.add_argument("--engines", default="local,dask", help="which of local, dask (and before) to run")
    a = ap.parse_args()
    from distributed import Client, LocalCluster

    work = Path(tempfile.mkdtemp(prefix="bench-campaign-")) if a.keep is None else a.keep
    work.mkdir(parents=True, exist_ok=True)
    spec = work / "spec.yaml"
    spec.write_text(yaml.safe_dump(spec_doc(a), sort_keys=False))
    small = work / "warm.yaml"
    small.write_text(yaml.safe_dump({**spec_doc(a), "base": {"reference": "ramp", "duration": 0.2},
                                     "axes": {"gamma": [0.0, 0.5], "motor": [1, 2]}}, sort_keys=False))
    quadftc = [sys.executable, "-m", "quadftc", "campaign"]
    env = dict(os.environ)
    # One task thread and one kernel thread per worker: N workers use N cores, as the local engine's kernel does.
    cluster = LocalCluster(n_workers=a.workers, threads_per_worker=1, processes=True, dashboard_address=None,
                           env={"NUMBA_NUM_THREADS": "1"})
    try:
        sched = cluster.scheduler_address
        with Client(sched) as client:
            seen = client.run(lambda: os.environ.get("NUMBA_NUM_THREADS"))
        if set(seen.values()) != {"1"}:
            raise SystemExit(f"the workers' NUMBA_NUM_THREADS: {seen}")
        print(f"spec {spec}: {yaml.safe_dump(spec_doc(a), default_flow_style=True).strip()}")
        print(f"dask: LocalCluster at {sched}, {a.workers} worker processes x 1 thread, NUMBA_NUM_THREADS=1 each; "
              f"local: one process, NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS', 'all cores')}")
        cmds = {"local": [*quadftc, str(spec), "--no-progress", "--chunk", str(a.chunk)],
                "dask": [*quadftc, str(spec), "--no-progress", "--chunk", str(a.chunk), "--engine", "dask",
                         "--scheduler", sched]}
        envs = {"local": env, "dask": env}
        if a.before is not None:
            cmds["before"] = cmds["local"]
            envs["before"] = {**env, "PYTHONPATH": str(a.before.resolve())}
        names = [n for n in a.engines.split(",") if n in cmds]
        if a.before is not None and "before" not in names:
            names.append("before")
        for name in names:  # kernels loaded (compiled if the cache is cold) in every process first
            cmd = cmds[name]
            out = work / f"warm-{name}"
            shutil.rmtree(out, ignore_errors=True)
            run([*cmd[:4], str(small), *cmd[5:], "--out", str(out)], envs[name], spec.parent)
        walls: dict[str, list[float]] = {n: [] for n in names}
        outs: dict[str, Path] = {}
        for r in range(a.repeat):
            for name in names[r % len(names):] + names[:r % len(names)]:  # the order rotated each repeat
                out = work / f"{name}-{r}"
                shutil.rmtree(out, ignore_errors=True)
                load = os.getloadavg()[0]
                wall, cpu = run([*cmds[name], "--out", str(out)], envs[name], spec.parent)
                walls[name].append(wall)
                outs[name] = out
                cpu_s = f", {cpu:.1f} s CPU" if name != "dask" else ""
                print(f"run {r + 1} {name:6s}: {wall:7.1f} s wall{cpu_s} (load average {load:.2f} at start, "
                      f"{os.getloadavg()[0]:.2f} at the end): {' '.join(cmds[name])} --out {out}", flush=True)
        tables = {n: pq.read_table(o / "results.parquet") for n, o in outs.items()}
        t = tables[names[0]]
        steps = sum(f * r for f, r in zip(t.column("flown_s").to_pylist(), t.column("physics_rate").to_pylist(),
                                          strict=True))
        print(f"{t.num_rows} flights, {steps / 1e6:.1f} M vehicle-steps flown (sum of flown_s x physics rate)")
        for name in names:
            w = sorted(walls[name])
            med = statistics.median(w)
            print(f"{name:6s}: median {med:.1f} s [{w[0]:.1f}-{w[-1]:.1f}] over {len(w)} runs = "
                  f"{steps / med / 1e6:.2f} M vehicle-steps/s, {t.num_rows / med:.0f} flights/s")
        for other in (n for n in ("dask", "before") if n in names and "local" in names):
            ratios = [d / loc for d, loc in zip(walls[other], walls["local"], strict=True)]
            ratio = statistics.median(walls[other]) / statistics.median(walls["local"])
            print(f"{other} / local: ratio of the medians {ratio:.3f}; per repeat "
                  f"{', '.join(f'{x:.3f}' for x in ratios)}")
        same = {n: tb.equals(t) for n, tb in tables.items()}
        print(f"rows equal to {names[0]}'s (the last run of each): "
              + ", ".join(f"{n} {'yes' if ok else 'NO'}" for n, ok in same.items())
              + (" (before is other code: its rows may differ in the last bits)" if "before" in same else ""))
    finally:
        cluster.close()
        if a.keep is None:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()

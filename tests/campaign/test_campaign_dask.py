"""--engine dask against a real scheduler and two real workers on loopback, one killed mid-campaign: the
scheduler redoes its chunks on the other, and the rows equal the local engine's, each flight once."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import yaml

from quadftc.lab.campaign.run import run_campaign
from quadftc.lab.campaign.spec import parse_spec
from support.dask_client import connect
from support.ports import free_tcp_port
from support.processes import child_env

pytestmark = pytest.mark.processes

SPEC = {"base": {"reference": "step", "duration": 12}, "laws": ["cismc", "aftc"],
        "axes": {"gamma": {"from": 0.0, "to": 0.5, "step": 0.1}, "motor": [1, 2], "fault_time": [1, 2, 3]}}
DASK = str(Path(sys.executable).parent / "dask")


@pytest.fixture
def cluster(tmp_path):
    port = free_tcp_port()
    address = f"tcp://127.0.0.1:{port}"
    logs = tmp_path / "logs"
    logs.mkdir()
    procs = {}

    def start(name, *args, env=None):
        out = open(logs / f"{name}.log", "w")  # noqa: SIM115 - closed with the process below
        # the checkout's code first on the path, as the client runs it (an installed quadftc may be another's)
        procs[name] = (subprocess.Popen([DASK, *args], stdout=out, stderr=subprocess.STDOUT, env=env or child_env()),
                       out)

    start("scheduler", "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard")
    # one kernel thread per worker: two workers share this machine's cores
    env = {**child_env(), "NUMBA_NUM_THREADS": "1"}
    for name in ("wa", "wb"):
        start(name, "worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard", "--name", name, env=env)
    client = None
    try:
        client = connect(address, 60, workers=2)
        yield address, client, procs
    finally:
        if client is not None:
            client.close(timeout=5)
        for proc, out in procs.values():
            if proc.poll() is None:
                proc.kill()
            proc.wait(timeout=30)
            out.close()


def _parts(out: Path) -> int:
    return len(list((out / "parts").glob("part-*.parquet")))


def test_dask_engine_with_a_worker_killed_gives_the_local_rows(cluster, tmp_path):
    address, client, procs = cluster
    spec = tmp_path / "spec.yaml"
    spec.write_text(yaml.safe_dump(SPEC, sort_keys=False))
    local = run_campaign(parse_spec(SPEC), spec.read_text(), tmp_path / "local", progress=False)

    out = tmp_path / "dask"
    proc = subprocess.Popen([sys.executable, "-m", "quadftc", "campaign", str(spec), "--out", str(out), "--engine",
                             "dask", "--scheduler", address, "--chunk", "2", "--no-progress"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None and _parts(out) < 2:
            time.sleep(0.005)
        assert proc.poll() is None, proc.communicate()
        workers = client.scheduler_info()["workers"]
        wa = next(addr for addr, w in workers.items() if w["name"] == "wa")
        busy = client.processing()[wa]
        procs["wa"][0].send_signal(signal.SIGKILL)
        before_kill = _parts(out)
        _, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert busy, "worker wa held no chunk when it was killed"
    n, chunks = 2 * 6 * 2 * 3, 2 * 2 * 3 * 3  # 12 groups of 6 gammas, each in 3 chunks of 2
    assert _parts(out) == chunks and before_kill < chunks  # every chunk once: the killed worker's were redone
    rows = pq.read_table(out / "results.parquet")
    assert rows.column("flight_id").to_pylist() == list(range(n))
    assert rows.equals(pq.read_table(local))


def test_workers_running_another_quadftc_are_refused_before_any_flight(tmp_path):
    import shutil

    repo = Path(__file__).resolve().parents[2]
    other = tmp_path / "other"
    for d in ("quadrotor", "quadlaws", "companion", "quadftc", "configs", "missions"):
        shutil.copytree(repo / d, other / d, ignore=shutil.ignore_patterns("__pycache__"))
    with open(other / "quadrotor" / "physics.py", "a") as f:
        f.write("\n# another version of the plant\n")
    port = free_tcp_port()
    address = f"tcp://127.0.0.1:{port}"
    logs = tmp_path / "logs"
    logs.mkdir()
    procs = []
    try:
        for args, env in ((["scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"], None),
                          (["worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard"],
                           {**os.environ, "PYTHONPATH": str(other)})):
            out = open(logs / f"{args[0]}.log", "w")  # noqa: SIM115 - closed with the process below
            procs.append((subprocess.Popen([DASK, *args], stdout=out, stderr=subprocess.STDOUT, env=env), out))
        connect(address, 60, workers=1).close(timeout=5)
        spec = tmp_path / "spec.yaml"
        spec.write_text(yaml.safe_dump(SPEC, sort_keys=False))
        r = subprocess.run([sys.executable, "-m", "quadftc", "campaign", str(spec), "--out", str(tmp_path / "out"),
                            "--engine", "dask", "--scheduler", address, "--no-progress"],
                           capture_output=True, text=True, timeout=120)
    finally:
        for proc, out in procs:
            proc.kill()
            proc.wait(timeout=30)
            out.close()
    assert r.returncode == 2, r.stderr
    assert "run another quadftc (code fingerprint" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert _parts(tmp_path / "out") == 0

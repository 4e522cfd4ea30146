"""The compose file's `campaign` profile, run as docs/campaigns.md says: a Dask scheduler and two workers from the
project's image (`--scale worker=2`), a campaign sent from the host with `--engine dask --scheduler` the published
port, and its rows equal to an `--engine local` run of the same spec on the host, bit for bit; both workers fly
chunks, each chunk once; `down` leaves nothing of the project."""

from __future__ import annotations

import os
import subprocess
import sys
import uuid
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import yaml
from docker_harness import COMPOSE_FILE, REPO, compose_command, docker, run

from support.dask_client import connect
from support.ports import free_tcp_port

pytestmark = pytest.mark.docker

# 2 laws x 3 gammas x 2 motors x 2 onsets = 24 flights of 12 s, in chunks of 3: 8 tasks for two workers.
SPEC = {"base": {"reference": "step", "duration": 12}, "laws": ["cismc", "aftc"],
        "axes": {"gamma": [0.0, 0.3, 0.6], "motor": [1, 2], "fault_time": [1.0, 2.5]}}
N_FLIGHTS, N_CHUNKS = 24, 8
UP_TIMEOUT_S = 120.0
CAMPAIGN_TIMEOUT_S = 300.0  # a bound; the flights take a few seconds


def _campaign(spec: Path, out: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return run([sys.executable, "-m", "quadftc", "campaign", str(spec), "--out", str(out), "--chunk", "3",
                "--no-progress", *extra], timeout=CAMPAIGN_TIMEOUT_S, env=env)


def test_campaign_profile_scheduler_and_two_workers_give_the_local_rows(docker_images: None, tmp_path: Path) -> None:
    project = f"qftccamp{uuid.uuid4().hex[:10]}"  # [a-z0-9]: what compose v1 and v2 both keep of a name
    port = free_tcp_port()
    env = {**os.environ, "DASK_BIND": "127.0.0.1", "DASK_PORT": str(port), "WORKER_THREADS": "1"}
    volumes_before = set(docker("volume", "ls", "-q", timeout=30).stdout.split())

    def compose(*args: str, timeout: float = 120.0, check: bool = True) -> subprocess.CompletedProcess[str]:
        return run([*compose_command(), "-f", str(COMPOSE_FILE), "-p", project, "--profile", "campaign", *args],
                   timeout=timeout, check=check, env=env)

    spec = tmp_path / "spec.yaml"
    spec.write_text(yaml.safe_dump(SPEC, sort_keys=False))
    client = None
    try:
        compose("up", "-d", "--no-build", "--scale", "worker=2", "scheduler", "worker", timeout=UP_TIMEOUT_S)
        address = f"tcp://127.0.0.1:{port}"
        client = connect(address, UP_TIMEOUT_S, workers=2)
        workers = client.scheduler_info()["workers"]
        assert len(workers) == 2 and len({w["host"] for w in workers.values()}) == 2, workers  # two containers
        assert set(client.run(lambda: os.environ.get("NUMBA_NUM_THREADS")).values()) == {"1"}

        dask = _campaign(spec, tmp_path / "dask", "--engine", "dask", "--scheduler", address)
        assert f"{N_FLIGHTS} flights" in dask.stdout, dask.stdout
        # a lambda: pickled by value (the workers cannot import this test module)
        executed = client.run(lambda dask_worker: dask_worker.state.executed_count)
    except BaseException:
        print(compose("logs", "--no-color", timeout=60, check=False).stdout[-4000:])
        raise
    finally:
        if client is not None:
            client.close(timeout=5)
        compose("down", "--volumes", "--remove-orphans", "--timeout", "10", timeout=180, check=False)
    labelled = [i for kind in (("ps", "-aq"), ("network", "ls", "-q"), ("volume", "ls", "-q"))
                for i in docker(*kind, "--filter", f"label=com.docker.compose.project={project}",
                                timeout=30).stdout.split()]
    new_volumes = set(docker("volume", "ls", "-q", timeout=30).stdout.split()) - volumes_before
    assert not labelled and not new_volumes, f"compose down left: {labelled} {sorted(new_volumes)}"

    assert sorted(executed.values())[0] > 0 and sum(executed.values()) == N_CHUNKS, executed  # both flew, once each
    assert len(list((tmp_path / "dask" / "parts").glob("part-*.parquet"))) == N_CHUNKS
    _campaign(spec, tmp_path / "local")
    rows = pq.read_table(tmp_path / "dask" / "results.parquet")
    assert rows.column("flight_id").to_pylist() == list(range(N_FLIGHTS))
    assert 0 < sum(rows.column("completed").to_pylist()) < N_FLIGHTS  # some flights crash: not a trivial table
    assert rows.equals(pq.read_table(tmp_path / "local" / "results.parquet"))

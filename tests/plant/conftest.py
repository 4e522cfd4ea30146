"""Fixtures for the plant's process tests (the harness is in plant_harness.py)."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from plant_harness import START_TIMEOUT_S, Peer, PlantProcess

from support.processes import child_env
from support.tiers import starts


@pytest.fixture
@starts("processes")
def start_plant(tmp_path: Path) -> Iterator[Callable[..., PlantProcess]]:
    started: list[PlantProcess] = []

    def start(*extra: str, gcs_key: bytes | None = None, comp_key: bytes | None = None,
              wait: bool = True) -> PlantProcess:
        gcs, comp = Peer(key=gcs_key), Peer(sysid=1, compid=196, key=comp_key)
        log_path = tmp_path / f"plant{len(started)}.log"
        args = [sys.executable, "-m", "sitl_plant", "--gcs", f"udpout:127.0.0.1:{gcs.port}",
                "--companion", f"udpout:127.0.0.1:{comp.port}", *extra]
        with open(log_path, "wb") as logf:
            proc = subprocess.Popen(args, stdout=logf, stderr=subprocess.STDOUT, env=child_env(), cwd=tmp_path)
        p = PlantProcess(proc, gcs, comp, log_path, args, [gcs, comp])
        started.append(p)
        if wait:
            try:
                gcs.expect("HEARTBEAT", START_TIMEOUT_S)
                comp.expect("HEARTBEAT", 5.0)
            except AssertionError:
                raise AssertionError(f"plant did not come up; log:\n{p.log()}") from None
        return p

    try:
        yield start
    finally:
        for p in started:
            if p.proc.poll() is None:
                p.proc.kill()
                p.proc.wait(10)
            for peer in p.peers:
                peer.close()

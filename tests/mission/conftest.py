"""The mission tests' fixtures: vehicles that follow the mission protocol's text, and a real sitl_plant."""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

import subprocess
import sys
from collections.abc import Iterator

import pytest
from mission_vehicle import Faults, SpecVehicle

from quadrotor.mission import MissionItem
from support.ports import free_udp_port
from support.processes import REPO, child_env, stop_process
from support.tiers import starts


@pytest.fixture
def vehicle_factory() -> Iterator:
    started: list[SpecVehicle] = []

    def start(faults: Faults | None = None, mission: list[MissionItem] | None = None, *, gcs_listens: bool = True,
              **kw) -> tuple[SpecVehicle, str]:
        port = free_udp_port()
        # like sitl_plant / PX4 SITL: the vehicle sends to the GCS's port; or the other way round
        vehicle_url, gcs_url = ((f"udpout:127.0.0.1:{port}", f"udpin:127.0.0.1:{port}") if gcs_listens
                                else (f"udpin:127.0.0.1:{port}", f"udpout:127.0.0.1:{port}"))
        v = SpecVehicle(vehicle_url, faults, mission, **kw)
        started.append(v)
        v.start()
        assert v.ready.wait(5.0) and v.error is None, v.error
        return v, gcs_url

    try:
        yield start
    finally:
        for v in started:
            v.stop_event.set()
        for v in started:
            v.join(5.0)
            assert not v.is_alive()
            assert v.error is None, v.error


@pytest.fixture
@starts("processes")
def plant() -> Iterator[str]:
    """``python -m sitl_plant`` sending to a GCS port of ours; yields the URL the ground side listens on."""
    gcs_port, companion_port = free_udp_port(), free_udp_port()
    proc = subprocess.Popen([sys.executable, "-m", "sitl_plant", "--gcs", f"udpout:127.0.0.1:{gcs_port}",
                             "--companion", f"udpout:127.0.0.1:{companion_port}", "--log-level", "WARNING"],
                            env=child_env(), cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        yield f"udpin:127.0.0.1:{gcs_port}"
        assert proc.poll() is None, f"sitl_plant exited early: {proc.stderr.read() if proc.stderr else ''}"
    finally:
        stop_process(proc)

"""The plant's configuration (what ``sitl_plant``'s command line resolves to) and the kernels' warm-up."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from quadrotor.fault import Fault
from quadrotor.geodetic import Home
from quadrotor.mismatch import Mismatch
from quadrotor.physics import Timing, Vehicle
from quadrotor.wire import encode_hil, encode_standard_into
from quadrotor.world import World
from sitl_plant.params import LOSS_LAND


@dataclass(frozen=True)
class PlantConfig:
    airframe: str = "paper"
    fault: Fault = field(default_factory=Fault)
    extra_faults: tuple[Fault, ...] = ()  # further faults (--fault), beside the SIM_FAULT_* one
    world: World = field(default_factory=World)
    mismatch: Mismatch = field(default_factory=Mismatch)  # scales of the true airframe
    gcs: str = "udpout:127.0.0.1:14550"
    gcs_listen: str | None = None
    companion: str = "udpout:127.0.0.1:14540"
    sysid: int = 1
    home: Home = field(default_factory=Home)
    realtime: bool = False
    physics_rate_hz: float = 1000.0
    state_rate_hz: float = 250.0
    tlog: str | None = None
    record: str | None = None
    log_dir: str | None = None  # the ULog directory (sitl_plant's command line: log, as PX4 SITL's rootfs/log)
    ulog: str | None = None  # one ULog file instead, started anew at each arming
    mcap: str | None = None  # the ULog's samples as an MCAP too, started anew at each arming
    signing_key: bytes | None = None  # every link
    companion_signing_key: bytes | None = None  # the companion link only (instead of signing_key there)
    resend_timeout_s: float = 0.05
    loss_timeout_s: float = 1.0
    loss_action: int = LOSS_LAND
    stats_path: str | None = None
    # Lockstep: after sending a state, poll the companion's socket this long before sleeping in select. A sleeping
    # process is woken ~30-40 us after the datagram arrives on this VM (80 us per UDP round trip between two
    # blocked processes, 16 us between two polling ones: benchmarks/bench_pingpong.py), which is most of the period.
    poll_s: float = 0.002
    # Real time: wake this long before each period's wall-clock slot and spin to it. Woken by its timer alone, a
    # process here starts a median 170 us and up to 3 ms late (benchmarks/bench_realtime.py); spinning the last
    # 0.5 ms makes it p99 20 us, for 1/8 of a core.
    spin_s: float = 0.0005
    # Lockstep pace as PX4 SITL's speed factor: mission time runs at most this many times the wall clock (the next
    # state waits for its wall slot); 0: as fast as the companion answers. The numbers are the same at any pace.
    speed_factor: float = 0.0
    # MAVLink routing between the links (sitl_plant/routing.py), as PX4 SITL's MAV_x_FORWARD = 1
    forward: bool = True


def warm_up_kernels(airframe: Any, timing: Timing, home: Home) -> None:
    """Load (or compile) the numba kernels now, not in the first control period of a mission."""
    scratch = Vehicle(airframe, timing=timing)
    scratch.reset()
    scratch.step(np.zeros(4))
    encode_standard_into(np.zeros(12), np.empty(12))
    encode_hil(np.zeros(12), home)

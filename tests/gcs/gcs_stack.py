"""Harness for the ground-station tests: the real plant and companion as processes on free loopback ports, a stock
ground station (MAVSDK-Python 4) connected to the plant's ground-station link, every wait bounded."""

from __future__ import annotations

import asyncio
import subprocess
import sys
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from support.ports import free_udp_port
from support.processes import child_env

START_TIMEOUT_S = 120.0  # a first start compiles the numba kernels (a minute on a loaded machine)
# the stack flies lockstep as fast as the two processes go (PX4 SITL's speed factor 0, whatever
# PX4_SIM_SPEED_FACTOR says): MAVSDK sees a vehicle in fast motion, as on a sped-up PX4 SITL; every wait below is
# on the vehicle's state, never on wall time alone
PLANT_PACE: tuple[str, ...] = ("--speed-factor", "0")
T = TypeVar("T")


@dataclass
class Stack:
    """sitl_plant and companion; the ground station connects at ``mavsdk_url``."""

    tmp: Path
    gcs_port: int
    procs: dict[str, subprocess.Popen[bytes]] = field(default_factory=dict)

    @property
    def mavsdk_url(self) -> str:
        return f"udpin://127.0.0.1:{self.gcs_port}"

    def log(self, name: str) -> str:
        p = self.tmp / f"{name}.log"
        return p.read_text(errors="replace") if p.exists() else ""

    def logs(self) -> str:
        return "\n".join(f"--- {n} ---\n{self.log(n)[-3000:]}" for n in self.procs)

    def start(self, name: str, args: list[str]) -> subprocess.Popen[bytes]:
        with open(self.tmp / f"{name}.log", "wb") as log:
            p = subprocess.Popen([sys.executable, "-m", *args], env=child_env(), stdout=log, stderr=subprocess.STDOUT,
                                 cwd=self.tmp)
        self.procs[name] = p
        return p

    def wait_log(self, name: str, text: str, timeout: float) -> None:
        end = time.monotonic() + timeout
        while text not in self.log(name):
            p = self.procs[name]
            assert p.poll() is None, f"{name} exited with {p.returncode}:\n{self.logs()}"
            assert time.monotonic() < end, f"no {text!r} from {name} within {timeout} s:\n{self.logs()}"
            time.sleep(0.05)

    def close(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                p.terminate()
        for p in self.procs.values():
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)


def start_stack(tmp: Path, plant_args: tuple[str, ...] = (), controller: str | None = "cismc") -> Stack:
    """The plant and (``controller`` not None) the companion flying that law."""
    s = Stack(tmp, free_udp_port())
    comp = free_udp_port()
    s.start("plant", ["sitl_plant", "--gcs", f"udpout:127.0.0.1:{s.gcs_port}", "--companion",
                      f"udpout:127.0.0.1:{comp}", "--tlog", str(tmp / "plant.tlog"), *PLANT_PACE, *plant_args])
    if controller is not None:
        s.start("companion", ["companion", "--connect", f"udpin:127.0.0.1:{comp}", "--controller", controller])
    s.wait_log("plant", "plant up", START_TIMEOUT_S)
    return s


async def first(agen: AsyncIterator[T], pred: Callable[[T], bool], timeout: float, what: str) -> T:
    """The first item of the subscription ``agen`` that satisfies ``pred``, within ``timeout`` seconds."""
    it = agen.__aiter__()
    end = time.monotonic() + timeout
    last: Any = None
    try:
        while (left := end - time.monotonic()) > 0:
            try:
                last = await asyncio.wait_for(it.__anext__(), left)
            except TimeoutError:
                break
            if pred(last):
                return last
    finally:
        await it.aclose()  # type: ignore[attr-defined]
    raise AssertionError(f"{what}: not within {timeout} s (last seen: {last!r})")

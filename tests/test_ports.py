"""The tests' one port allocator (tests/support/ports.py): disjoint slices per pytest-xdist worker, below the
ports the kernel hands out and below the band quadftc fly picks from, each port free when handed out."""

from __future__ import annotations

import itertools
import socket

import pytest

from support import ports


def test_the_workers_slices_are_disjoint_and_fill_the_band_under_quadftc_flys():
    low = 32768  # Linux's default ip_local_port_range starts here
    slices = [ports.worker_slice(f"gw{i}", "3", low) for i in range(3)]
    for a, b in itertools.pairwise(slices):
        assert a.stop <= b.start  # disjoint, in worker order
    assert slices[0].start == low - 2 * ports.BAND and slices[-1].stop <= low - ports.BAND
    assert ports.worker_slice(None, None, low) == range(low - 2 * ports.BAND, low - ports.BAND)  # not under xdist
    assert ports.worker_slice("gw0", "1", 4000).start == 1024  # never a privileged port


@pytest.mark.parametrize("kind", [socket.SOCK_DGRAM, socket.SOCK_STREAM])
def test_ports_are_free_distinct_and_from_this_workers_slice(kind):
    take = ports.free_udp_port if kind == socket.SOCK_DGRAM else ports.free_tcp_port
    got = [take() for _ in range(50)]
    assert len(set(got)) == len(got)  # handed out in turn, not the same one again
    assert all(p in ports._SLICE for p in got)
    for p in got[:5]:
        with socket.socket(socket.AF_INET, kind) as s:
            s.bind(("127.0.0.1", p))  # free: nothing of ours holds it


def test_a_port_in_use_is_skipped():
    first = ports.free_udp_port()
    ports._next -= 1  # the allocator would hand out `first` again next
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", first))
        assert ports.free_udp_port() != first

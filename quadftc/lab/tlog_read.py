"""What a flight's ``.tlog`` tells a converter: the vehicle's texts (with their boot time), its parameters, and
where mission time started (``FLIGHT_T0``).

A tlog holds both directions and every component; only what the autopilot (system 1 by default, component 1) sent
counts. A ``STATUSTEXT`` carries no time of its own: it is given the newest ``time_boot_ms`` the vehicle had sent
before it, the time the vehicle said it at, to within one telemetry interval. Chunked texts (MAVLink 2 ``id`` /
``chunk_seq``) are joined. The tlog holds what the vehicle sent on each of its links: a text is kept once.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from mavframe import param_value
from mavframe.dialect import mavutil
from quadrotor.protocol import FLIGHT_T0_NAME


@dataclass
class TlogFacts:
    texts: list[tuple[int, int, str]] = field(default_factory=list)  # (boot us, severity, text)
    params: dict[str, tuple[float, bool]] = field(default_factory=dict)  # name -> (last value, is an integer)
    flight_t0_ms: int | None = None  # the last flight's


def read_tlog(path: Path, sysid: int = 1, compid: int = 1) -> TlogFacts:
    facts = TlogFacts()
    conn = mavutil.mavlink_connection(str(path), dialect="common", robust_parsing=True)
    boot_ms = 0
    chunks: dict[int, list[str]] = {}
    try:
        while True:
            m = conn.recv_match()
            if m is None:
                break
            if m.get_srcSystem() != sysid or m.get_srcComponent() != compid:
                continue
            t = m.get_type()
            if hasattr(m, "time_boot_ms") and t != "NAMED_VALUE_INT":
                boot_ms = max(boot_ms, int(m.time_boot_ms))
            if t == "STATUSTEXT":
                text = m.text if isinstance(m.text, str) else m.text.decode("ascii", "replace")
                tid, seq = getattr(m, "id", 0), getattr(m, "chunk_seq", 0)
                if tid:
                    # the same chunks come once per link the vehicle sent them on, interleaved: A0 B0 A1 B1
                    if seq == 0:
                        chunks[tid] = [text]
                    elif tid in chunks and len(chunks[tid]) == seq:
                        chunks[tid].append(text)
                    else:
                        continue
                    if len(text) == 50:
                        continue  # more chunks follow
                    text = "".join(chunks.pop(tid))
                said = (boot_ms * 1000, int(m.severity), text)
                if said not in facts.texts[-4:]:  # once, though the tlog has it once per link
                    facts.texts.append(said)
            elif t == "PARAM_VALUE":
                name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode("ascii", "replace")
                integer = m.param_type == param_value.INT32
                facts.params[name.rstrip("\x00")] = (param_value.decode(m.param_value, m.param_type), integer)
            elif t == "NAMED_VALUE_INT" and m.name == FLIGHT_T0_NAME:
                facts.flight_t0_ms = int(m.value)
    finally:
        conn.close()
    return facts

"""A ULog (format version 1) writer, as PX4's logger writes the format (docs.px4.io, "ULog File Format").

The file: a 16-byte header (magic ``ULog\\x01\\x12\\x35``, version 1, the start time in microseconds), the flag
bits message ('B', straight after the header), then the definitions section (formats 'F', info 'I', initial
parameters 'P' and their defaults 'Q'), then the data section, which starts with the first subscription 'A' and
holds the samples 'D', logged strings 'L', parameter changes 'P' and sync markers 'S'. Every message is
``uint16 msg_size, uint8 msg_type`` and ``msg_size`` bytes, little-endian, packed (no padding between fields).

Only whole messages reach the file: messages are packed into a buffer of our own that goes to the operating system
with one ``os.write`` when it passes ``buffer_bytes`` and at :meth:`flush`, never in pieces. A process killed with
SIGKILL therefore leaves a file that ends on a message boundary, readable up to its last whole message (what it had
not flushed is lost, as with PX4's logger when the power goes). Storage errors are the caller's to handle
(``OSError`` from :meth:`flush`/:meth:`close`).
"""

from __future__ import annotations

import os
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field

MAGIC = b"ULog\x01\x12\x35"
VERSION = 1
SYNC_MAGIC = bytes((0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12))
# ULog's field types -> struct codes (the 'char' type is text: a char[n] array packs as n bytes)
TYPE_CODES = {"int8_t": "b", "uint8_t": "B", "int16_t": "h", "uint16_t": "H", "int32_t": "i", "uint32_t": "I",
              "int64_t": "q", "uint64_t": "Q", "float": "f", "double": "d", "bool": "?", "char": "c"}
# The log levels of 'L' messages: the ASCII digit of the syslog level, which MAVLink's MAV_SEVERITY numbers are
# (PX4's logger writes ``severity + '0'``).
LEVEL_BASE = ord("0")
DEFAULT_TYPE_SYSTEM = 1  # 'Q' default_types bit 0: the system-wide default
_HEAD = struct.Struct("<HB")
_INFO_SCALARS = {"int32_t": "<i", "uint32_t": "<I", "int64_t": "<q", "uint64_t": "<Q", "float": "<f",
                 "double": "<d", "uint8_t": "<B", "int8_t": "<b"}


@dataclass(frozen=True)
class Topic:
    """One logged topic: its name and its fields as (ULog type, name); a field ``float[4] q`` is ("float[4]", "q").
    The first field is ``uint64_t timestamp``, as ULog requires."""

    name: str
    fields: tuple[tuple[str, str], ...]
    struct: struct.Struct = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.fields or self.fields[0] != ("uint64_t", "timestamp"):
            raise ValueError(f"topic {self.name}: the first field must be 'uint64_t timestamp'")
        codes = []
        for typ, _name in self.fields:
            base, n = _array(typ)
            codes.append(f"{n}s" if base == "char" else TYPE_CODES[base] * n)
        object.__setattr__(self, "struct", struct.Struct("<" + "".join(codes)))

    def format_text(self) -> str:
        return f"{self.name}:" + "".join(f"{t} {n};" for t, n in self.fields)

    @property
    def size(self) -> int:
        return self.struct.size


def _array(typ: str) -> tuple[str, int]:
    if typ.endswith("]"):
        base, _, n = typ[:-1].partition("[")
        return base, int(n)
    return typ, 1


class UlogWriter:
    """Writes one ULog file. Definitions (:meth:`info`, :meth:`param`, :meth:`add_topic`) before the first
    :meth:`subscribe`; after it, :meth:`data`, :meth:`log`, :meth:`param` (a change) and :meth:`sync`."""

    def __init__(self, path: str | os.PathLike[str], start_us: int, buffer_bytes: int = 1 << 16) -> None:
        self.path = os.fspath(path)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._buf = bytearray()
        self._limit = buffer_bytes
        self._topics: dict[str, Topic] = {}
        self._packers: dict[int, struct.Struct] = {}  # msg_id -> header + payload of its 'D' message
        self._ids: dict[tuple[str, int], int] = {}
        self.in_data = False
        self.bytes_written = 0
        self._buf += MAGIC + bytes((VERSION,)) + struct.pack("<Q", start_us)
        # flag bits: no compatible or incompatible flags, no appended data
        self._message("B", bytes(16) + bytes(24))

    # -- definitions -----------------------------------------------------------------------------------------
    def add_topic(self, topic: Topic) -> None:
        if self.in_data:
            raise RuntimeError("formats belong in the definitions section")
        self._topics[topic.name] = topic
        self._message("F", topic.format_text().encode("ascii"))

    def info(self, key: str, value: str | int | float, typ: str | None = None) -> None:
        """An information message: text as ``char[n]``, else ``typ`` (int32_t, uint32_t, float...)."""
        self._message("I", _key_value(key, value, typ))

    def info_multiple(self, key: str, value: str, continued: bool = False) -> None:
        self._message("M", bytes((1 if continued else 0,)) + _key_value(key, value, None))

    def param(self, name: str, value: float, integer: bool) -> None:
        """A parameter: its initial value in the definitions section, a change in the data section."""
        self._message("P", _param_key_value(name, value, integer))

    def default_param(self, name: str, value: float, integer: bool) -> None:
        self._message("Q", bytes((DEFAULT_TYPE_SYSTEM,)) + _param_key_value(name, value, integer))

    # -- data ------------------------------------------------------------------------------------------------
    def subscribe(self, name: str, multi_id: int = 0) -> int:
        """Start logging ``name`` (an 'A' message); the id its samples carry."""
        topic = self._topics[name]
        msg_id = len(self._ids)
        self._ids[(name, multi_id)] = msg_id
        self.in_data = True
        self._message("A", struct.pack("<BH", multi_id, msg_id) + name.encode("ascii"))
        # one struct packs the whole 'D' message: size, type, msg_id, then the topic's fields
        self._packers[msg_id] = struct.Struct("<HBH" + topic.struct.format[1:])
        return msg_id

    def data(self, msg_id: int, values: Sequence[object]) -> None:
        """A sample. Kept in the buffer until :meth:`flush` or the next other message passes ``buffer_bytes`` (the
        caller flushes at least once a second: FlightUlog's sync)."""
        p = self._packers[msg_id]
        self._buf += p.pack(p.size - 3, 0x44, msg_id, *values)  # 0x44: 'D'

    def over_limit(self) -> bool:
        return len(self._buf) >= self._limit

    def log(self, level: int, t_us: int, text: str) -> None:
        """A logged string ('L') at syslog ``level`` 0 (emergency) - 7 (debug), as MAVLink's severities."""
        self._message("L", struct.pack("<BQ", LEVEL_BASE + max(0, min(7, level)), t_us)
                      + text.encode("utf-8", "replace"))

    def sync(self) -> None:
        self._message("S", SYNC_MAGIC)

    # -- the file --------------------------------------------------------------------------------------------
    def _message(self, kind: str, payload: bytes) -> None:
        if len(payload) > 0xFFFF:
            raise ValueError(f"ULog message {kind!r} of {len(payload)} bytes is too long")
        self._buf += _HEAD.pack(len(payload), ord(kind)) + payload
        if len(self._buf) >= self._limit:
            self.flush()

    def flush(self) -> None:
        if self._fd < 0 or not self._buf:
            return
        done = 0
        try:
            with memoryview(self._buf) as view:
                while done < len(view):
                    done += os.write(self._fd, view[done:])
        except OSError:
            # a full disk takes part of the buffer, then refuses: cut the file back to the messages it had whole
            # (truncating needs no space)
            os.ftruncate(self._fd, self.bytes_written)
            raise
        self.bytes_written += done
        self._buf.clear()

    def close(self) -> None:
        if self._fd < 0:
            return
        try:
            self.flush()
        finally:
            os.close(self._fd)
            self._fd = -1

    def abandon(self) -> None:
        """Close without writing what the buffer holds (a disk that failed a write): the file keeps its whole
        messages."""
        self._buf.clear()
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    @property
    def closed(self) -> bool:
        return self._fd < 0


def _key_value(key: str, value: str | int | float, typ: str | None) -> bytes:
    if isinstance(value, str):
        raw = value.encode("utf-8", "replace")
        k = f"char[{len(raw)}] {key}".encode("ascii")
        return bytes((len(k),)) + k + raw
    if typ is None:
        typ = "int32_t" if isinstance(value, int) else "float"
    k = f"{typ} {key}".encode("ascii")
    return bytes((len(k),)) + k + struct.pack(_INFO_SCALARS[typ], value)


def _param_key_value(name: str, value: float, integer: bool) -> bytes:
    typ = "int32_t" if integer else "float"
    k = f"{typ} {name}".encode("ascii")
    v = struct.pack("<i", int(round(value))) if integer else struct.pack("<f", value)
    return bytes((len(k),)) + k + v

"""What the plant's FTP server serves: a read-only tree that holds nothing but the vehicle's own output.

    /                    the root
    /@PARAM/param.pck    the parameters, packed as ArduPilot's @PARAM file (MAVProxy reads them this way in one
                         round trip instead of one PARAM_VALUE each); query strings ``withdefaults=1``,
                         ``start=N``, ``count=N``
    /<name>              each file the plant writes (``--tlog``, ``--record``), under its own name, once it exists
    /fs/microsd/log/...  the vehicle's ULogs where PX4 keeps them (``YYYY-MM-DD/HH_MM_SS.ulg``; ``--ulog PATH``: its
                         name), read-only as the rest

Nothing else resolves, so no path leads out of the tree: ``..`` stops at the root, as in a chroot, and any name
that is not one of the above is ``FileNotFound``. A file is measured when it is opened (after the plant flushes it):
a download gets it as it was then, while the plant goes on writing.

The @PARAM/param.pck format (ArduPilot's libraries/AP_Filesystem/README.md, read by MAVProxy's param module): a
little-endian header ``uint16 magic`` (0x671b, or 0x671c with defaults), ``uint16 num_params`` (in this file),
``uint16 total_params`` (on the vehicle); then per parameter one byte ``type | flags << 4`` (type 3 = int32, 4 =
float; flag 1: a default follows the value), one byte ``common_len | (name_len - 1) << 4`` (name bytes shared with
the previous name, and the number of new ones), the new name bytes, the value and, flagged, the default. Integer
parameters are int32 and the others float, as their ``PARAM_VALUE`` types; a default is sent only where it
differs.
ArduPilot pads entries so that none crosses a read block: it builds the file as it is read, and a block re-read
after a parameter changed could otherwise split a value. Here the file is built once at open, so every read of one
session sees the same bytes and no padding is needed.
"""

from __future__ import annotations

import errno
import os
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sitl_plant.ftp import Entry, Err, FtpError
from sitl_plant.params import PARAM_DEFS, Params

PARAM_DIR = "@PARAM"
PARAM_FILE = "param.pck"
PCK_MAGIC, PCK_MAGIC_DEFAULTS = 0x671B, 0x671C
PCK_TYPE_INT32, PCK_TYPE_FLOAT = 3, 4
PCK_FLAG_DEFAULT = 1
_F32, _I32 = struct.Struct("<f"), struct.Struct("<i")


def pack_params(params: Iterable[tuple[str, float, float, bool]], total: int, with_defaults: bool = False) -> bytes:
    """``params``: (name, value, default, is an integer) in the vehicle's index order."""
    body = bytearray()
    prev = b""
    count = 0
    for name, value, default, integer in params:
        raw = name.encode("ascii")
        if not 1 <= len(raw) <= 16:
            raise ValueError(f"parameter name {name!r} must be 1-16 ASCII characters")
        common = 0
        while common < min(len(raw) - 1, len(prev), 15) and raw[common] == prev[common]:
            common += 1
        new = raw[common:]
        if integer:
            kind, v, d, fmt = PCK_TYPE_INT32, int(value), int(default), _I32
        else:
            kind, v, d, fmt = PCK_TYPE_FLOAT, np.float32(value), np.float32(default), _F32
        flags = PCK_FLAG_DEFAULT if with_defaults and d != v else 0
        body += bytes([kind | flags << 4, common | (len(new) - 1) << 4]) + new + fmt.pack(v)
        if flags:
            body += fmt.pack(d)
        prev = raw
        count += 1
    return struct.pack("<HHH", PCK_MAGIC_DEFAULTS if with_defaults else PCK_MAGIC, count, total) + bytes(body)


def _query(text: str) -> tuple[bool, int, int | None]:
    """``withdefaults=1&start=N&count=N`` -> (with_defaults, start, count); FtpError for anything else."""
    with_defaults, start, count = False, 0, None
    for part in filter(None, text.split("&")):
        key, _, val = part.partition("=")
        if not val.isdigit() or key not in ("withdefaults", "start", "count"):
            raise FtpError(Err.FILE_NOT_FOUND)
        if key == "withdefaults":
            with_defaults = int(val) != 0
        elif key == "start":
            start = int(val)
        else:
            count = int(val)
    return with_defaults, start, count


def _parts(path: str) -> list[str]:
    out: list[str] = []
    for p in path.split("/"):
        if p in ("", "."):
            continue
        if p == "..":
            if out:
                out.pop()
            continue
        out.append(p)
    return out


class BytesFile:
    def __init__(self, data: bytes) -> None:
        self.data = data
        self.size = len(data)

    def read(self, offset: int, n: int) -> bytes:
        return self.data[offset:offset + n]

    def close(self) -> None:
        self.data = b""


class DiskFile:
    def __init__(self, path: Path) -> None:
        self.fd = os.open(path, os.O_RDONLY)
        self.size = os.fstat(self.fd).st_size

    def read(self, offset: int, n: int) -> bytes:
        n = max(0, min(n, self.size - offset))
        return os.pread(self.fd, n, offset) if n else b""

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


@dataclass(frozen=True)
class Output:
    """A file the plant writes, and how to push what it buffered to disk before it is read."""
    path: Path
    flush: Callable[[], None]


LOG_ROOT = ("fs", "microsd", "log")


class PlantFiles:
    """``logs()``: the vehicle's ULogs as (their path under /fs/microsd/log, the file), and how to flush the one
    being written."""

    def __init__(self, params: Callable[[], list[tuple[str, float, float, bool]]],
                 outputs: Iterable[Output] = (),
                 logs: Callable[[], list[tuple[str, Path]]] = lambda: [],
                 flush_logs: Callable[[], None] = lambda: None) -> None:
        self.params = params
        self.outputs = {o.path.name: o for o in outputs}
        self.logs, self.flush_logs = logs, flush_logs

    def _log_tree(self) -> dict[tuple[str, ...], Path]:
        self.flush_logs()
        return {(*LOG_ROOT, *rel.split("/")): p for rel, p in self.logs() if p.is_file()}

    def _log_dir(self, parts: list[str]) -> list[Entry] | None:
        """The entries of a directory on the way to or under /fs/microsd/log (there once a log exists); None if
        ``parts`` is none of them."""
        n = len(parts)
        tree = self._log_tree()
        below = [k for k in tree if len(k) > n and list(k[:n]) == parts]
        if not below:
            return None
        out: dict[str, Entry] = {}
        for k in sorted(below):
            name = k[n]
            out[name] = Entry(name, False, tree[k].stat().st_size) if len(k) == n + 1 else Entry(name, True)
        return list(out.values())

    def _param_pck(self, query: str) -> bytes:
        with_defaults, start, count = _query(query)
        every = self.params()
        end = len(every) if count is None else min(len(every), start + count)
        return pack_params(every[start:end], len(every), with_defaults)

    def _existing(self) -> list[Output]:
        return [o for o in self.outputs.values() if o.path.is_file()]

    def list(self, path: str) -> list[Entry]:
        parts = _parts(path)
        if not parts:
            outs = self._existing()
            for o in outs:
                o.flush()  # the size listed is what a download will get
            logs = [Entry(LOG_ROOT[0], True)] if self._log_tree() else []
            return [Entry(PARAM_DIR, True), *logs] + [Entry(o.path.name, False, o.path.stat().st_size) for o in outs]
        if parts == [PARAM_DIR]:
            return [Entry(PARAM_FILE, False, len(self._param_pck("")))]
        if len(parts) == 1 and parts[0] in self.outputs and self.outputs[parts[0]].path.is_file():
            raise FtpError(Err.FAIL_ERRNO, errno.ENOTDIR)
        entries = self._log_dir(parts)
        if entries is not None:
            return entries
        if tuple(parts) in self._log_tree():
            raise FtpError(Err.FAIL_ERRNO, errno.ENOTDIR)
        raise FtpError(Err.FILE_NOT_FOUND)

    def open(self, path: str) -> BytesFile | DiskFile:
        name, _, query = path.partition("?")
        parts = _parts(name)
        if parts == [PARAM_DIR, PARAM_FILE]:
            return BytesFile(self._param_pck(query))
        if query:
            raise FtpError(Err.FILE_NOT_FOUND)
        if not parts or parts == [PARAM_DIR]:
            raise FtpError(Err.FAIL_ERRNO, errno.EISDIR)
        if parts[0] == LOG_ROOT[0]:
            path = self._log_tree().get(tuple(parts))
            if path is None:
                raise FtpError(Err.FAIL_ERRNO, errno.EISDIR) if self._log_dir(parts) is not None else \
                    FtpError(Err.FILE_NOT_FOUND)
            try:
                return DiskFile(path)
            except OSError as e:
                raise FtpError(Err.FAIL_ERRNO, e.errno or 0) from None
        out = self.outputs.get(parts[0]) if len(parts) == 1 else None
        if out is None or not out.path.is_file():
            raise FtpError(Err.FILE_NOT_FOUND)
        out.flush()
        try:
            return DiskFile(out.path)
        except OSError as e:
            raise FtpError(Err.FAIL_ERRNO, e.errno or 0) from None


def param_entries(params: Params) -> list[tuple[str, float, float, bool]]:
    """(name, value, default, is an integer) of every parameter, in PARAM_VALUE index order."""
    defs = {d.name: d for d in PARAM_DEFS}
    return [(n, params[n], defs[n].default, defs[n].integer) for n in params.names()]

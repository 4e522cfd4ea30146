"""What both mission file formats share: the error type, what a file holds, the number texts that read back
exactly (float32 as its shortest decimal, 1e-7 degrees with all seven decimals), and the checks of each field,
whose errors name the file, the item and the field."""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from decimal import ROUND_HALF_EVEN, Decimal
from typing import Any

import numpy as np

from mavframe.dialect import common  # the standard's names, for error messages
from quadrotor.geodetic import Home
from quadrotor.mission import POSITION_COMMANDS, SUPPORTED_FRAMES, MissionError, MissionItem, validate_item

PLAN = "plan"
WAYPOINTS = "waypoints"
COMMAND_NAMES = {16: "MAV_CMD_NAV_WAYPOINT", 21: "MAV_CMD_NAV_LAND", 22: "MAV_CMD_NAV_TAKEOFF"}
FRAME_NAMES = {0: "MAV_FRAME_GLOBAL", 3: "MAV_FRAME_GLOBAL_RELATIVE_ALT", 5: "MAV_FRAME_GLOBAL_INT",
                6: "MAV_FRAME_GLOBAL_RELATIVE_ALT_INT"}
F32_MAX = float(np.finfo(np.float32).max)
E7 = Decimal(10) ** 7


class MissionFileError(ValueError):
    """A mission file that cannot be used; the message names the file, the item and the field."""


@dataclass(frozen=True)
class MissionFile:
    """What a mission file holds: the items (seq 0 first) and, for a ``.plan``, the planned home."""

    items: list[MissionItem]
    home: Home | None
    format: str


# --------------------------------------------------------------------------------------------------- numbers


def f32_text(v: float) -> str:
    """The shortest decimal text that parses back to the float32 ``v`` (``nan`` for NaN)."""
    if math.isnan(v):
        return "nan"
    text = np.format_float_positional(np.float32(v), unique=True, trim="-")
    if struct.pack("<f", float(text)) != struct.pack("<f", v):  # double rounding; never seen, but be exact
        text = repr(float(v))
    return text


def lat_lon_text(e7: int) -> str:
    sign = "-" if e7 < 0 else ""
    whole, frac = divmod(abs(e7), 10**7)
    return f"{sign}{whole}.{frac:07d}"


def e7_from_decimal(d: Decimal) -> int:
    return int((d * E7).quantize(Decimal(1), rounding=ROUND_HALF_EVEN))


def same_items(a: list[MissionItem] | tuple[MissionItem, ...], b: list[MissionItem] | tuple[MissionItem, ...]) -> bool:
    """Bit-exact equality of two missions, NaN params included (``==`` on dataclasses says NaN != NaN)."""
    return len(a) == len(b) and all(item_key(x) == item_key(y) for x, y in zip(a, b, strict=True))


def item_key(item: MissionItem) -> tuple:
    bits = struct.pack("<5f", item.param1, item.param2, item.param3, item.param4, item.z)
    return (item.seq, item.command, item.frame, item.x, item.y, item.autocontinue, item.current, bits)


# --------------------------------------------------------------------------------------------------- checks


class Where:
    """Builds error messages: file, item, field."""

    def __init__(self, path: str, item: str):
        self.path = path
        self.item = item

    def error(self, field: str, problem: str) -> MissionFileError:
        return MissionFileError(f"{self.path}: {self.item}: {field} {problem}")


def check_int(where: Where, field: str, value: Any, allowed: tuple[int, int]) -> int:
    lo, hi = allowed
    if isinstance(value, bool) or not isinstance(value, int):
        raise where.error(field, f"= {value!r} must be an integer in [{lo}, {hi}]")
    if not lo <= value <= hi:
        raise where.error(field, f"= {value} is out of range; allowed [{lo}, {hi}]")
    return value


def check_command(where: Where, field: str, command: int) -> None:
    check_supported(where, field, command, POSITION_COMMANDS, "MAV_CMD", COMMAND_NAMES)


def check_frame(where: Where, field: str, frame: int) -> None:
    check_supported(where, field, frame, SUPPORTED_FRAMES, "MAV_FRAME", FRAME_NAMES)


def check_supported(where: Where, field: str, value: int, supported: Any, enum: str, names: dict[int, str]) -> None:
    if value in supported:
        return
    name = mav_enum_name(enum, value)
    what = f"{value} ({name}) is not supported" if name else f"{value} is not a known {enum}"
    allowed = ", ".join(f"{k} {v}" for k, v in names.items())
    raise where.error(field, f"= {what}; allowed: {allowed}")


def mav_enum_name(enum: str, value: int) -> str | None:
    entry = common.enums.get(enum, {}).get(value)
    if entry is None or entry.name.endswith("_ENUM_END"):
        return None
    return entry.name


def check_f32(where: Where, field: str, value: float, *, nan_ok: bool) -> float:
    if math.isnan(value):
        if nan_ok:
            return float("nan")
        raise where.error(field, "= NaN must be a finite number")
    if math.isinf(value):
        raise where.error(field, f"= {value} must be a finite number")
    with np.errstate(over="ignore"):
        single = np.float32(value)
    if np.isinf(single):
        raise where.error(field, f"= {value!r} does not fit a MAVLink float (|x| <= {F32_MAX:.6g})")
    return float(single)


def check_degrees(where: Where, field: str, d: Decimal, limit: int) -> int:
    if not d.is_finite():
        raise where.error(field, f"= {d} must be a finite number of degrees")
    if not -limit <= d <= limit:
        raise where.error(field, f"= {d} is out of range; allowed [-{limit}, {limit}] degrees")
    return e7_from_decimal(d)


def final_check(where: Where, item: MissionItem) -> MissionItem:
    try:
        validate_item(item)
    except MissionError as exc:
        # validate_item names "mission item N"; the file location is more useful here
        raise MissionFileError(f"{where.path}: {where.item}: {str(exc).split(': ', 1)[-1]}") from None
    return item


def check_not_empty(path: str, items: list[MissionItem]) -> None:
    if not items:
        raise MissionFileError(f"{path}: the mission is empty: it needs at least one waypoint")


# --------------------------------------------------------------------------------------------------- .plan


def checked_for_save(path: str, items: list[MissionItem] | tuple[MissionItem, ...]) -> list[MissionItem]:
    out = []
    for i, item in enumerate(items):
        if item.seq != i:
            raise MissionFileError(f"{path}: item {i}: seq = {item.seq}, expected {i}")
        final_check(Where(path, f"item {i}"), item)
        out.append(item)
    check_not_empty(path, out)
    return out

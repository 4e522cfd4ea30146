"""Geofence and rally plans as PX4 keeps them: the items' checks (what ``mavlink_mission.cpp`` and the navigator's
``geofence.cpp`` accept) and the geometry the breach check asks about.

A fence plan (``MAV_MISSION_TYPE_FENCE``) is a list of areas: a polygon is a run of consecutive
``MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION`` (5001) or ``_EXCLUSION`` (5002) items, each carrying the polygon's
vertex count in param1 (at least 3, the same on every vertex); a circle is one ``MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION``
(5003) or ``_EXCLUSION`` (5004) item, param1 its radius in metres. ``MAV_CMD_NAV_FENCE_RETURN_POINT`` (5000) is kept
and sent back but, as in PX4, not used. A rally plan (``MAV_MISSION_TYPE_RALLY``) is a list of
``MAV_CMD_NAV_RALLY_POINT`` (5100) items. Every item is in a global frame (0, 3, 5, 6), as PX4 requires.

The geometry is done in the local ENU frame about the plant's origin (metres): over a fence's few hundred metres
the difference from PX4's latitude/longitude ray casting is below a millimetre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mavframe.dialect import mavlink as mav
from quadrotor.geodetic import Home, geodetic_to_enu
from quadrotor.mission import RELATIVE_FRAMES, MissionItem

FENCE_RETURN_POINT = mav.MAV_CMD_NAV_FENCE_RETURN_POINT  # 5000
POLYGON_INCLUSION = mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION  # 5001
POLYGON_EXCLUSION = mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION  # 5002
CIRCLE_INCLUSION = mav.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION  # 5003
CIRCLE_EXCLUSION = mav.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION  # 5004
RALLY_POINT = mav.MAV_CMD_NAV_RALLY_POINT  # 5100
POLYGONS = (POLYGON_INCLUSION, POLYGON_EXCLUSION)
CIRCLES = (CIRCLE_INCLUSION, CIRCLE_EXCLUSION)
FENCE_COMMANDS = (FENCE_RETURN_POINT, *POLYGONS, *CIRCLES)
COMMAND_NAMES = {FENCE_RETURN_POINT: "FENCE_RETURN_POINT", POLYGON_INCLUSION: "FENCE_POLYGON_VERTEX_INCLUSION",
                 POLYGON_EXCLUSION: "FENCE_POLYGON_VERTEX_EXCLUSION", CIRCLE_INCLUSION: "FENCE_CIRCLE_INCLUSION",
                 CIRCLE_EXCLUSION: "FENCE_CIRCLE_EXCLUSION", RALLY_POINT: "RALLY_POINT"}
GLOBAL_FRAMES = (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_INT,
                 mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
# PX4's dataman (DM_KEY_FENCE_POINTS_MAX, DM_KEY_SAFE_POINTS_MAX): more items are MAV_MISSION_NO_SPACE
MAX_FENCE_ITEMS = 64
MAX_RALLY_POINTS = 32


class PlanError(ValueError):
    """An item or plan refused: ``result`` the MAV_MISSION_RESULT, the message names the item and the field."""

    def __init__(self, result: int, text: str) -> None:
        super().__init__(text)
        self.result = result


def _allowed(commands: tuple[int, ...]) -> str:
    return ", ".join(f"{c} {COMMAND_NAMES[c]}" for c in commands)


def _check_common(item: MissionItem, what: str) -> None:
    where = f"{what} item {item.seq}"
    if item.frame not in GLOBAL_FRAMES:
        raise PlanError(mav.MAV_MISSION_UNSUPPORTED_FRAME, f"{where}: frame {item.frame} is not supported; allowed: "
                        "0 GLOBAL, 3 GLOBAL_RELATIVE_ALT, 5 GLOBAL_INT, 6 GLOBAL_RELATIVE_ALT_INT")
    if not -900_000_000 <= item.x <= 900_000_000:
        raise PlanError(mav.MAV_MISSION_INVALID_PARAM5_X,
                        f"{where}: latitude {item.x * 1e-7!r} is out of range; allowed [-90, 90] degrees")
    if not -1_800_000_000 <= item.y <= 1_800_000_000:
        raise PlanError(mav.MAV_MISSION_INVALID_PARAM6_Y,
                        f"{where}: longitude {item.y * 1e-7!r} is out of range; allowed [-180, 180] degrees")


class FenceChecker:
    """The fence items checked as they arrive, in order: each item alone, and each polygon's run of vertices (the
    same command and vertex count on each, as many vertices as the count says)."""

    def __init__(self) -> None:
        self._polygon: tuple[int, int, int] | None = None  # command, vertex count, first seq
        self._left = 0  # vertices still to come in the polygon being read

    def add(self, item: MissionItem) -> None:
        where = f"fence item {item.seq}"
        if item.command not in FENCE_COMMANDS:
            raise PlanError(mav.MAV_MISSION_UNSUPPORTED, f"{where}: command {item.command} is not a fence item; "
                            f"allowed: {_allowed(FENCE_COMMANDS)}")
        _check_common(item, "fence")
        p1 = item.param1
        if item.command in POLYGONS:
            if not (math.isfinite(p1) and p1 == round(p1) and p1 >= 3):
                raise PlanError(mav.MAV_MISSION_INVALID_PARAM1, f"{where}: vertex count (param1) = {p1!r} must be a "
                                "whole number >= 3 (a polygon has at least 3 vertices)")
            count = int(p1)
            if self._left > 0:
                assert self._polygon is not None
                cmd, n, first = self._polygon
                if (item.command, count) != (cmd, n):
                    raise PlanError(mav.MAV_MISSION_INVALID_PARAM1,
                                    f"{where}: the polygon from item {first} has {n} vertices of command {cmd}, but "
                                    f"this vertex is command {item.command} with vertex count {count}")
                self._left -= 1
            else:
                self._polygon = (item.command, count, item.seq)
                self._left = count - 1
            return
        self._end_polygon(item.seq)
        if item.command in CIRCLES and not (math.isfinite(p1) and p1 > 0.0):
            raise PlanError(mav.MAV_MISSION_INVALID_PARAM1,
                            f"{where}: radius (param1) = {p1!r} m must be a finite number > 0")

    def _end_polygon(self, seq: int) -> None:
        if self._left > 0:
            assert self._polygon is not None
            _, n, first = self._polygon
            raise PlanError(mav.MAV_MISSION_INVALID_PARAM1 if seq >= 0 else mav.MAV_MISSION_INVALID,
                            f"fence item {first}: the polygon has {n} vertices (param1) but "
                            f"{'the fence ends' if seq < 0 else f'item {seq} is not one of them'} after "
                            f"{n - self._left}")

    def finish(self) -> None:
        self._end_polygon(-1)


def check_rally_item(item: MissionItem) -> None:
    where = f"rally item {item.seq}"
    if item.command != RALLY_POINT:
        raise PlanError(mav.MAV_MISSION_UNSUPPORTED,
                        f"{where}: command {item.command} is not a rally point; allowed: {_allowed((RALLY_POINT,))}")
    _check_common(item, "rally")
    if not math.isfinite(item.z):
        raise PlanError(mav.MAV_MISSION_INVALID_PARAM7, f"{where}: altitude {item.z!r} must be a finite number")


def item_enu(item: MissionItem, origin: Home) -> np.ndarray:
    """An item's point in the local frame (ENU metres about ``origin``); relative altitudes about the origin, as
    the missions take them."""
    alt = item.z + origin.alt_m if item.frame in RELATIVE_FRAMES else item.z
    return np.array(geodetic_to_enu(item.lat_deg, item.lon_deg, alt, origin))


@dataclass(frozen=True)
class Area:
    """One inclusion or exclusion area: a polygon's vertices or a circle's centre, east/north metres."""

    command: int
    first_seq: int
    points: np.ndarray  # (n, 2)
    radius: float = 0.0
    # the check runs every control period: each edge's (e_i, n_i, n_j, de/dn) as Python floats, the circle's
    # centre likewise (numpy's element access would cost ~9 us a vertex)
    _edges: tuple[tuple[float, float, float, float], ...] = field(init=False, repr=False, compare=False)
    _centre: tuple[float, float] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        pts = [(float(e), float(n)) for e, n in self.points]
        edges = []
        for i, (ei, ni) in enumerate(pts):
            ej, nj = pts[i - 1]
            if nj != ni:  # a horizontal edge never crosses the ray's line
                edges.append((ei, ni, nj, (ej - ei) / (nj - ni)))
        object.__setattr__(self, "_edges", tuple(edges))
        object.__setattr__(self, "_centre", pts[0])

    @property
    def inclusion(self) -> bool:
        return self.command in (POLYGON_INCLUSION, CIRCLE_INCLUSION)

    @property
    def name(self) -> str:
        shape = "polygon" if self.command in POLYGONS else "circle"
        return f"{'inclusion' if self.inclusion else 'exclusion'} {shape} (item {self.first_seq})"

    def contains(self, e: float, n: float) -> bool:
        if self.command in CIRCLES:
            de, dn = e - self._centre[0], n - self._centre[1]
            return de * de + dn * dn < self.radius * self.radius
        # PNPOLY (W. R. Franklin), as PX4's Geofence::insidePolygon: a ray along the first axis, each edge from
        # vertex j = i - 1 to vertex i
        inside = False
        for ei, ni, nj, slope in self._edges:
            if (ni >= n) != (nj >= n) and e <= slope * (n - ni) + ei:
                inside = not inside
        return inside

    def allows(self, e: float, n: float) -> bool:
        """Inside an inclusion, outside an exclusion."""
        return self.contains(e, n) == self.inclusion


def fence_areas(items: tuple[MissionItem, ...], origin: Home) -> list[Area]:
    """The areas of a checked fence plan."""
    areas: list[Area] = []
    k = 0
    while k < len(items):
        it = items[k]
        if it.command in POLYGONS:
            n = int(it.param1)
            pts = np.array([item_enu(v, origin)[:2] for v in items[k:k + n]])
            areas.append(Area(it.command, it.seq, pts))
            k += n
            continue
        if it.command in CIRCLES:
            areas.append(Area(it.command, it.seq, item_enu(it, origin)[None, :2], float(it.param1)))
        k += 1
    return areas

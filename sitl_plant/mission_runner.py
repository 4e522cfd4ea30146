"""A PX4 mission (not the paper's timed kind, quadrotor.mission_items) flown item by item as PX4's navigator flies
it on a multicopter, each leg through the trajectory generator (sitl_plant/navigator.py):

* NAV_WAYPOINT: to the point (acceptance radius param2, NAV_ACC_RAD if 0; heading param4, NaN: the heading kept,
  or towards the ROI), MISSION_ITEM_REACHED, then the hold time param1.
* NAV_TAKEOFF: straight up to the item's altitude. NAV_LAND: to the point (if given), then down to touchdown.
* NAV_LOITER_TIME: to the point, held param1 s; NAV_LOITER_UNLIM: to the point, held until another command;
  NAV_LOITER_TURNS: a multicopter stops at the point (the turns are a fixed-wing's), then goes on.
* NAV_DELAY: held where it is for param1 s. NAV_RETURN_TO_LAUNCH: the vehicle switches to RTL.
* DO_JUMP: to item param1, param2 times. DO_CHANGE_SPEED: param2 m/s (-1: unchanged) horizontally (param1 0/1)
  or for the climb (2) and descent (3). DO_SET_HOME: param1 1 here, else the item's point. DO_SET_ROI_LOCATION /
  DO_SET_ROI_NONE: the heading faces the point / no longer.
* Camera, gimbal, servo and trigger items: skipped, as PX4 skips them without the device (said once each).

A mission started on the ground whose first position item is not a takeoff climbs first, straight up to that item's
altitude (at least MIS_TAKEOFF_ALT), as PX4 does.
"""

from __future__ import annotations

import itertools
import math
from typing import Any, Protocol

import numpy as np

from mavframe.dialect import mavlink as mav
from quadrotor.geodetic import Home, geodetic_to_enu
from quadrotor.mission import RELATIVE_FRAMES, MissionItem
from quadrotor.mission_items import (
    DO_CHANGE_SPEED,
    DO_JUMP,
    DO_SET_HOME,
    DO_SET_ROI_LOCATION,
    DO_SET_ROI_NONE,
    NAV_DELAY,
    NAV_LAND,
    NAV_LOITER_TIME,
    NAV_LOITER_TURNS,
    NAV_LOITER_UNLIM,
    NAV_RETURN_TO_LAUNCH,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    SKIPPED,
)
from sitl_plant import navigator as nav
from sitl_plant.params import Params

NAV_ITEMS = (NAV_WAYPOINT, NAV_TAKEOFF, NAV_LAND, NAV_LOITER_TIME, NAV_LOITER_UNLIM, NAV_LOITER_TURNS)


class RunnerHost(Protocol):
    """What the runner steers: the flight modes (their generator, the vehicle's state) and the links."""

    params: Params
    home: Home

    def fly(self, phase: nav.Phase) -> None: ...  # a new leg, the set-point carried on (continuous)
    def position(self) -> np.ndarray: ...
    def yaw(self) -> float: ...
    def setpoint_position(self) -> np.ndarray: ...
    def arrived(self) -> bool: ...  # the leg's goal reached (set-point there, vehicle within its radius)
    def statustext(self, severity: int, text: str) -> None: ...
    def broadcast(self, msg: Any) -> None: ...
    def set_home(self, enu: np.ndarray) -> None: ...
    def rtl(self) -> None: ...
    def finished(self) -> None: ...  # the last item done: Hold there


class MissionRunner:
    def __init__(self, host: RunnerHost, items: tuple[MissionItem, ...]) -> None:
        self.host = host
        self.items = items
        self.current = 0
        self.state = "idle"  # idle, flying (a leg), holding (until hold_until_us), loiter (forever), done
        self.hold_until_us = 0
        self.speed_xy: float | None = None
        self.speed_up: float | None = None
        self.speed_dn: float | None = None
        self.roi: np.ndarray | None = None
        self.jumps_done: dict[int, int] = {}
        self.skipped_said: set[int] = set()
        self.landing = False

    # -- geometry ----------------------------------------------------------------------------------------------
    def point(self, it: MissionItem) -> np.ndarray:
        home = self.host.home
        alt = it.z if it.frame in RELATIVE_FRAMES else it.z - home.alt_m
        if it.x == 0 and it.y == 0:  # no position given: here, at the item's altitude
            p = self.host.position()
            return np.array([p[0], p[1], alt])
        e, n, _ = geodetic_to_enu(it.lat_deg, it.lon_deg, home.alt_m, home)
        return np.array([e, n, alt])

    def heading(self, target: np.ndarray, yaw_deg: float) -> float:
        if self.roi is not None:
            d = self.roi[:2] - target[:2]
            if math.hypot(d[0], d[1]) > 0.5:
                return math.atan2(d[1], d[0])
        if math.isfinite(yaw_deg):
            return math.atan2(math.sin(math.pi / 2.0 - math.radians(yaw_deg)),
                              math.cos(math.pi / 2.0 - math.radians(yaw_deg)))
        return self.host.yaw()

    def _leg(self, target: np.ndarray, yaw: float, descend: bool = False, accept: float | None = None) -> None:
        g = nav.Goal(target, yaw, descend=descend, speed_xy=self.speed_xy, speed_up=self.speed_up,
                     speed_dn=self.speed_dn, accept_m=accept)
        self.host.fly(nav.Phase([g], "land" if descend else "hold"))

    # -- progress ----------------------------------------------------------------------------------------------
    def start(self, item: int, on_ground: bool) -> None:
        self.current = max(0, min(item, len(self.items) - 1))
        self.state = "idle"
        if on_ground:
            first = next((it for it in self.items[self.current:] if it.command in NAV_ITEMS), None)
            if first is not None and first.command != NAV_TAKEOFF:
                alt = max(self.point(first)[2], self.host.params["MIS_TAKEOFF_ALT"])
                p = self.host.position()
                self._leg(np.array([p[0], p[1], alt]), self.host.yaw())
                self.state = "takeoff"
                return
        self._begin_item()

    def _announce_current(self) -> None:
        self.host.broadcast(mav.MAVLink_mission_current_message(self.current, len(self.items),
                                                                mav.MISSION_STATE_ACTIVE, 1))

    def _reached(self) -> None:
        self.host.broadcast(mav.MAVLink_mission_item_reached_message(self.current))

    def _next(self) -> None:
        self.current += 1
        if self.current >= len(self.items):
            self.current = len(self.items) - 1
            self.state = "done"
            self.host.finished()
            return
        self._begin_item()

    def _begin_item(self) -> None:
        """Start the current item; the DO items take effect at once and the next item follows (bounded: a mission
        of DO items only, or a DO_JUMP loop without a position item, ends after one pass over the items)."""
        for _ in range(2 * len(self.items) + 2):
            self._announce_current()
            it = self.items[self.current]
            c = it.command
            if c in NAV_ITEMS or c in (NAV_DELAY, NAV_RETURN_TO_LAUNCH):
                self._begin_nav(it)
                return
            target = self._do(it)
            if target is None:
                self.current += 1
            else:
                self.current = target
            if self.current >= len(self.items):
                self.current = len(self.items) - 1
                self.state = "done"
                self.host.finished()
                return
        self.host.statustext(mav.MAV_SEVERITY_WARNING, "mission: no position item left to fly; Hold")
        self.state = "done"
        self.host.finished()

    def _do(self, it: MissionItem) -> int | None:
        """A DO item (or a skipped one): its effect; the item to go on with (None: the next)."""
        c = it.command
        if c == DO_JUMP:
            target, repeat = int(it.param1), int(it.param2)
            done = self.jumps_done.get(it.seq, 0)
            if repeat < 0 or done < repeat:
                self.jumps_done[it.seq] = done + 1
                return target
            return None
        if c == DO_CHANGE_SPEED:
            speed = it.param2
            if math.isfinite(speed) and speed > 0.0:
                kind = int(it.param1) if math.isfinite(it.param1) else 1
                if kind in (0, 1):
                    self.speed_xy = min(speed, self.host.params["MPC_XY_VEL_MAX"])
                elif kind == 2:
                    self.speed_up = speed
                elif kind == 3:
                    self.speed_dn = speed
        elif c == DO_SET_HOME:
            self.host.set_home(self.host.position() if it.param1 == 1.0 else self.point(it))
        elif c == DO_SET_ROI_LOCATION:
            self.roi = self.point(it)
        elif c == DO_SET_ROI_NONE:
            self.roi = None
        elif c in SKIPPED and c not in self.skipped_said:
            self.skipped_said.add(c)
            name, device = SKIPPED[c]
            self.host.statustext(mav.MAV_SEVERITY_INFO, f"mission: {name} ({c}) skipped, this vehicle has no {device}")
        return None

    def _begin_nav(self, it: MissionItem) -> None:
        c = it.command
        if c == NAV_RETURN_TO_LAUNCH:
            self.state = "done"
            self.host.rtl()
            return
        if c == NAV_DELAY:
            p = self.host.setpoint_position()
            self._leg(p, self.host.yaw())
            self.state = "holding"
            self.hold_until_us = -round(max(it.param1, 0.0) * 1e6)  # negative: set from the next step's time
            return
        target = self.point(it)
        if c == NAV_TAKEOFF:
            p = self.host.position()
            target = np.array([p[0], p[1], max(target[2], p[2])])
        if c == NAV_LAND:
            target[2] = self.host.position()[2]  # across at the altitude it is at, then down
        accept = it.param2 if c == NAV_WAYPOINT and math.isfinite(it.param2) and it.param2 > 0.0 else None
        self._leg(target, self.heading(target, it.param4), accept=accept)
        self.state = "flying"

    def step(self, t_us: int) -> None:
        """After each period (the set-point already stepped): an item's leg reached, a hold over."""
        if self.state == "takeoff":
            if self.host.arrived():
                self._begin_item()
            return
        if self.state == "holding":
            if self.hold_until_us < 0:
                self.hold_until_us = t_us - self.hold_until_us
            if t_us >= self.hold_until_us:
                self._next()
            return
        if self.state != "flying" or not self.host.arrived():
            return
        it = self.items[self.current]
        c = it.command
        self._reached()
        if c == NAV_LAND:
            p = self.host.setpoint_position()
            self._leg(np.array([p[0], p[1], 0.0]), self.host.yaw(), descend=True)
            self.state = "landing"
        elif c == NAV_LOITER_UNLIM:
            self.state = "loiter"
        elif c in (NAV_WAYPOINT, NAV_LOITER_TIME) and it.param1 > 0.0:
            self.state = "holding"
            self.hold_until_us = t_us + round(it.param1 * 1e6)
        else:
            self._next()


def distance_error(items: tuple[MissionItem, ...], home: Home, here: np.ndarray, p: Params) -> str | None:
    """PX4's feasibility checks on distances: the first waypoint within MIS_DIST_1WP of the vehicle, consecutive
    waypoints within MIS_DIST_WPS of each other (0 turns a check off); None when the mission passes."""
    pts = []
    for it in items:
        if it.command in NAV_ITEMS and not (it.x == 0 and it.y == 0):
            e, n, _ = geodetic_to_enu(it.lat_deg, it.lon_deg, home.alt_m, home)
            pts.append((it.seq, e, n))
    if not pts:
        return None
    first, wps = p["MIS_DIST_1WP"], p["MIS_DIST_WPS"]
    d = math.hypot(pts[0][1] - here[0], pts[0][2] - here[1])
    if first > 0 and d > first:
        return f"the first waypoint (item {pts[0][0]}) is {d:.0f} m away, more than MIS_DIST_1WP {first:g} m"
    for (s0, e0, n0), (s1, e1, n1) in itertools.pairwise(pts):
        d = math.hypot(e1 - e0, n1 - n0)
        if wps > 0 and d > wps:
            return f"items {s0} and {s1} are {d:.0f} m apart, more than MIS_DIST_WPS {wps:g} m"
    return None

"""One answer per state: the lockstep rules of the companion's control loop.

For each state (mission time t_us) the companion answers ``HIL_ACTUATOR_CONTROLS`` with that time_usec:
- while it flies the mission: the controller's motor commands w^2 / w^2max, mode SAFETY_ARMED | CUSTOM_MODE_ENABLED;
- otherwise: zeros with the armed flag clear (the plant then waits and resends);
- a state whose time it has already answered (a resend after a lost datagram) gets the same answer again, without
  a second controller update, so no integrator advances twice;
- a state older than the last one answered is a late datagram and is not answered at all;
- a state at t = 0 after later ones means the mission was started again: the controller starts from zero.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

import numpy as np

from companion.record import FlightRecord
from companion.state_input import MeasuredState
from companion.stats import LoopStats
from mavframe.dialect import FLYING_MODE
from quadlaws.bumpless import bumpless_switch
from quadlaws.controller import C_USAT, C_W2, O_W2, Controller

log = logging.getLogger(__name__)

N_CONTROLS = 16
ZERO_CONTROLS = (0.0,) * N_CONTROLS


class LockstepResponder:
    def __init__(self, controller: Controller, stats: LoopStats, record: FlightRecord | None = None) -> None:
        self.controller = controller
        self.stats = stats
        self.record = record
        self._last_t_us: int | None = None
        self._cached: tuple[tuple[float, ...], int] = (ZERO_CONTROLS, 0)
        self._pending: Controller | None = None
        self.switch_log: list[dict[str, object]] = []
        self.stale = 0
        self._unrecorded: int | None = None  # t_us of an update whose record row is not written yet
        self.esc_pending: np.ndarray | None = None  # rpm of an ESC_TELEMETRY_1_TO_4 not yet given to the controller
        self._on_leg = False  # the last update flew a set-point: the next one without resumes the mission

    @property
    def last_t_us(self) -> int | None:
        return self._last_t_us

    def start_mission(self) -> None:
        """A new flight: the controller starts from zero state, the mission from its start."""
        self.controller.reset()
        self._on_leg = False
        if self.controller.shift_s != 0.0:
            self.controller.set_schedule(self.controller.schedule)
        self._unrecorded = None
        if self.record is not None:
            self.record.restart()
        self._last_t_us = None
        self._cached = (ZERO_CONTROLS, 0)

    def request_switch(self, new: Controller) -> None:
        """Fly ``new`` from the next controller update on, taking over bumplessly (see :mod:`quadlaws.bumpless`)."""
        self._pending = new

    def answer(self, state: MeasuredState, flying: bool,
               setpoint: tuple[np.ndarray, np.ndarray, float] | None = None,
               resume_item: Callable[[], int] | None = None) -> tuple[tuple[float, ...], int] | None:
        """(controls[16], mode) for this state, or None for a late datagram that gets no answer. ``setpoint``: the
        vehicle's set-point for this state (a flight mode other than the timed mission); without one the mission
        is flown, and after set-points (a new leg) from the item ``resume_item()`` says, its time shifted to now."""
        if not flying:
            return ZERO_CONTROLS, 0
        last = self._last_t_us
        if last is not None:
            if state.t_us == last:
                self.stats.resends += 1
                return self._cached
            if state.t_us < last:
                if state.t_us != 0:
                    self.stale += 1
                    return None
                self.start_mission()
        self.record_pending()
        t0 = time.perf_counter()
        ctl = self.controller
        if self._pending is not None:
            new, self._pending = self._pending, None
            bumpless = bool(ctl.state.any())
            if bumpless:
                try:
                    bumpless_switch(ctl, new, state.t, state.xm)
                except (ArithmeticError, ValueError):  # e.g. a diverged state: take over the output stage only
                    log.exception("bumpless transfer failed; the new law starts from the filter state alone")
                    new.state[:] = 0.0
                    new.state[C_USAT:C_W2 + 4] = ctl.state[C_USAT:C_W2 + 4]
                    bumpless = False
            self.switch_log.append({"t_us": state.t_us, "from": ctl.config.law, "to": new.config.law,
                                    "bumpless": bumpless})
            self.controller = ctl = new
        if setpoint is not None:
            self._on_leg = True
        elif self._on_leg:
            self._on_leg = False
            k = resume_item() if resume_item is not None else 0
            times = ctl.schedule.times
            k = min(max(k, 0), len(times) - 1)
            ctl.set_schedule(ctl.schedule, state.t - float(times[k]))
        esc, self.esc_pending = self.esc_pending, None
        if esc is not None and getattr(ctl, "esc_period_us", 0) > 0:  # only laws that read the ESCs take it
            out = ctl.update(state.t, state.xm, esc, setpoint)
        else:
            out = ctl.update(state.t, state.xm, None, setpoint)
        w2_max = ctl.airframe.w2_max
        controls = (out[O_W2] / w2_max, out[O_W2 + 1] / w2_max, out[O_W2 + 2] / w2_max, out[O_W2 + 3] / w2_max,
                    *ZERO_CONTROLS[4:])
        self.stats.add_compute(time.perf_counter() - t0)
        self.stats.updates += 1
        self._last_t_us = state.t_us
        self._cached = (controls, FLYING_MODE)
        self._unrecorded = state.t_us
        return self._cached

    def record_pending(self) -> None:
        """Write the last update's row; the daemon calls it after the answer is on its way (off the critical
        path), and every update first writes the previous one, so no row is lost."""
        if self._unrecorded is not None and self.record is not None:
            self.record.add(self._unrecorded, self.controller.out)
        self._unrecorded = None

    @property
    def output(self) -> np.ndarray:
        return self.controller.out

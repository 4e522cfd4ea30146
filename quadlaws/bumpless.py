"""Switching the control law in flight without a bump (a bumpless transfer): the framework's half.

The framework hands the new law the output stage as it is (the saturation filter's state u_sat, the last motor
commands, the motor-range counter) and then the law's own hand-over, one contract (:class:`quadlaws.law.Handover`:
the time, the measured state, the filter state the first command should equal):
- a compiled law's ``Law.bumpless(handover)`` hook sets ``handover.state``, its own state, with
  ``handover.probe(state)`` to try a state on the real kernel; without a hook the law starts from zero;
- a plain Python law is reset and, if it has a ``bumpless(t, x, u_sat)`` method, told the same three values (its
  state lives in the object).
The built-in cascades' hook is :mod:`quadlaws.cascade_bumpless`, which alone knows their state layout.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from quadlaws.law import Handover, LawCommand
from quadlaws.law_kernels import C_CLIP_W2, C_LAW, C_USAT, C_W2, O_PHID, O_REF, O_THETAD, O_UCMD
from quadlaws.reference import N_REF

if TYPE_CHECKING:  # for the annotations only: the controller calls into this module, not the other way round
    from quadlaws.controller import Controller


def _prober(new: Controller, t: float, xm: np.ndarray, cst: np.ndarray) -> Callable[[np.ndarray], LawCommand]:
    """``new``'s command at (t, xm) with the framework's header ``cst`` and a trial law state; ``new`` unchanged."""
    def probe(law_state: np.ndarray) -> LawCommand:
        saved = new.state.copy()
        new.state[:C_LAW] = cst[:C_LAW]
        new.state[C_LAW:] = law_state
        out = new.update(t, xm).copy()
        new.state[:] = saved
        return LawCommand(u_cmd=out[O_UCMD:O_UCMD + 4], att=out[O_PHID:O_PHID + 2], ref=out[O_REF:O_REF + N_REF])

    return probe


def bumpless_switch(old: Controller, new: Controller, t: float, xm: np.ndarray) -> None:
    """Initialise ``new`` so that ``new.update(t, xm)`` commands what ``old``'s filter holds now."""
    cst = np.zeros_like(new.state)
    cst[C_USAT:C_USAT + 4] = old.state[C_USAT:C_USAT + 4]
    cst[C_W2:C_W2 + 4] = old.state[C_W2:C_W2 + 4]
    cst[C_CLIP_W2] = old.state[C_CLIP_W2]
    u_sat = cst[C_USAT:C_USAT + 4].copy()
    if new.impl is not None:  # a plain Python law
        new.state[:] = cst
        new.impl.reset()
        hook = getattr(new.impl, "bumpless", None)
        if hook is not None:
            hook(t, xm, u_sat)
    else:
        if new.law.bumpless is not None:
            handover = Handover(t=t, x=xm, u_sat=u_sat, state=cst[C_LAW:], prm=new.prm, gains=new.gains,
                                old_law=old.law, old_state=old.state[C_LAW:].copy(),
                                old_attitude=(float(old.out[O_PHID]), float(old.out[O_THETAD])),
                                probe=_prober(new, t, xm, cst))
            new.law.bumpless(handover)
        new.state[:] = cst
    new.out[:] = old.out

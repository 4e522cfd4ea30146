"""The one place where values that came off the wire are checked before the companion computes with them.

pymavlink decodes any bit pattern a sender chose: a float field may hold NaN or infinity, and a frame may claim any
system and component. A message that fails here is counted (``LinkStats.rx_invalid``) and dropped by the link
before any handler sees it, so no handler needs to defend itself against a value it cannot convert. What is checked
is what the companion does arithmetic or integer conversion on; the meaning of a value (a mission item's command,
its hold time) is the mission checks' business (:func:`quadrotor.mission.validate_item`), which report errors
instead of dropping.
"""

from __future__ import annotations

import math
from typing import Any

# (field, lowest, highest) per message type: the value must be finite and within these bounds
_FINITE: dict[str, tuple[tuple[str, float, float], ...]] = {
    # the deprecated float item carries degrees; they become 1e-7 degree integers
    "MISSION_ITEM": (("x", -90.0, 90.0), ("y", -180.0, 180.0), ("z", -math.inf, math.inf)),
    "PARAM_VALUE": (("param_value", -math.inf, math.inf),),
}


# (field, lowest, highest): NaN allowed (an item without a position, DO_CHANGE_SPEED as MAVSDK writes it, has NaN
# altitude; a timed mission's items are checked finite by quadrotor.mission.validate_item, which says which one)
_FINITE_OR_NAN: dict[str, tuple[tuple[str, float, float], ...]] = {
    "MISSION_ITEM_INT": (("z", -math.inf, math.inf),),
}


def invalid_reason(msg: Any) -> str | None:
    """Why ``msg`` (a decoded pymavlink message) cannot be used, or None if it can."""
    for name, lo, hi in _FINITE_OR_NAN.get(msg.get_type(), ()):
        v = getattr(msg, name)
        if not (math.isnan(v) or (math.isfinite(v) and lo <= v <= hi)):
            return f"{msg.get_type()}.{name} = {v!r} is not NaN or a finite number in [{lo:g}, {hi:g}]"
    for name, lo, hi in _FINITE.get(msg.get_type(), ()):
        v = getattr(msg, name)
        if not (math.isfinite(v) and lo <= v <= hi):
            return f"{msg.get_type()}.{name} = {v!r} is not a finite number in [{lo:g}, {hi:g}]"
    return None

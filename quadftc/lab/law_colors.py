"""One colour per law, the same in every figure: a fixed mapping from the law's name, so cismc is blue in a
comparison, a sweep, the report and a campaign's curves alike, and two laws never share a line colour.

The registered laws take the palette in the registry's order (quadftc's own first: cismc blue, pid red, aftc
green, as the figures always drew them); a law beyond the palette or from a file takes the entry its name hashes to
(CRC-32: the same in every process, unlike Python's salted ``hash``). Only if that entry is already taken in the same
figure does a law move on, to the next free entry. Orange is not in the palette: it marks the fault onset.
"""

from __future__ import annotations

import zlib
from collections.abc import Iterable

from quadlaws.registry import law_names

PALETTE = ("tab:blue", "tab:red", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan",
           "tab:gray")


def law_color(name: str) -> str:
    """The law's own colour (what it gets wherever no other law in the figure holds it)."""
    registered = law_names()
    if name in registered and registered.index(name) < len(PALETTE):
        return PALETTE[registered.index(name)]
    return PALETTE[zlib.crc32(name.encode()) % len(PALETTE)]


def law_colors(names: Iterable[str]) -> dict[str, str]:
    """A colour for each law of one figure, all different while the palette lasts, each law's own where it can."""
    names = list(dict.fromkeys(names))
    own = {n: law_color(n) for n in names}
    taken: set[str] = set()
    out: dict[str, str] = {}
    # the laws whose own colour nobody else in the figure wants keep it; then the rest, in the figure's order
    for n in sorted(names, key=lambda n: (sum(own[m] == own[n] for m in names) > 1, names.index(n))):
        c = own[n]
        if c in taken and len(taken) < len(PALETTE):
            start = PALETTE.index(c)
            c = next(PALETTE[(start + k) % len(PALETTE)] for k in range(len(PALETTE))
                     if PALETTE[(start + k) % len(PALETTE)] not in taken)
        taken.add(c)
        out[n] = c
    return {n: out[n] for n in names}

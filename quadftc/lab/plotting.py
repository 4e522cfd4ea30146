"""Whether the plots can be drawn: matplotlib is the ``plot`` extra, so that the daemons install without it.

A flight, a comparison or a sweep without matplotlib still writes its summary, CSV and tables and says once, in
one line, how to get the plots; the report, whose figures are its content, refuses to start without it.
"""

from __future__ import annotations

import sys
from types import ModuleType

INSTALL_HINT = "pip install 'quadftc[plot]' (or scripts/setup)"
_told = False


def matplotlib_missing() -> bool:
    try:
        import matplotlib  # noqa: F401 - optional: the plot extra
    except ModuleNotFoundError:
        return True
    return False


def plots_module() -> ModuleType | None:
    """:mod:`quadftc.lab.plots`, or None after a one-line notice on stderr when matplotlib is not installed."""
    global _told
    if matplotlib_missing():
        if not _told:
            print(f"plots skipped: matplotlib is not installed; {INSTALL_HINT}", file=sys.stderr)
            _told = True
        return None
    from quadftc.lab import plots  # optional: matplotlib, checked above

    return plots

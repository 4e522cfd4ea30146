"""What a flight shows on stderr while it flies: a progress bar (tqdm: mission seconds flown, the speed against
real time, the time left, and the error, motors and fault) on a terminal, a line every few simulated seconds
otherwise (logs, CI)."""

from __future__ import annotations

import sys
from typing import Any, TextIO

from tqdm import tqdm

LOG_EVERY_S = 5.0  # not a terminal: simulated seconds between lines


class Progress:
    def __init__(self, label: str, stream: TextIO | None = None, enabled: bool = True) -> None:
        self.label = label
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = enabled and hasattr(self.stream, "isatty") and self.stream.isatty()
        self._next_sim = 0.0
        self._bar: Any = None

    def update(self, t_s: float, duration_s: float, err_m: float, w2: tuple[float, ...], fault: str,
               rtf: float | None) -> None:
        if not self.enabled:
            return
        w = " ".join(f"{v:.2f}" for v in w2)
        if self.tty:
            if self._bar is None:
                # the rate tqdm shows is mission seconds per wall second: the speed against real time
                self._bar = tqdm(total=duration_s, desc=self.label, unit="s", file=self.stream, mininterval=0.2,
                                 dynamic_ncols=True, bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.2f}/"
                                 "{total:g} s [{elapsed}<{remaining}, {rate_fmt}] {postfix}")
            self._bar.set_postfix_str(f"pos err {err_m:6.3f} m  w2/w2max [{w}]  fault: {fault}", refresh=False)
            self._bar.update(max(0.0, min(t_s, duration_s) - self._bar.n))
            return
        if t_s < self._next_sim:
            return
        self._next_sim = (int(t_s / LOG_EVERY_S) + 1) * LOG_EVERY_S
        speed = f"  {rtf:.1f}x real time" if rtf else ""
        self.stream.write(f"{self.label}: t={t_s:6.2f}/{duration_s:g} s  pos err {err_m:6.3f} m  w2/w2max [{w}]  "
                          f"fault: {fault}{speed}\n")
        self.stream.flush()

    def message(self, text: str) -> None:
        if not self.enabled:
            return
        self.done()
        self.stream.write(f"{self.label}: {text}\n")
        self.stream.flush()

    def done(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

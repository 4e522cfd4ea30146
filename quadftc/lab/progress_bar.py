"""A count of finished items on stderr, with the rate and the time left (tqdm): sweeps' vehicles, campaigns'
flights. Drawn only on a terminal unless forced."""

from __future__ import annotations

from typing import Any

from tqdm import tqdm


class CountBar:
    """A ``progress(done, total)`` callback (the batch's), drawn by tqdm."""

    def __init__(self, label: str, unit: str = "flight", initial: int = 0, force: bool = False) -> None:
        self.label, self.unit, self.initial = label, unit, initial
        self.disable: bool | None = False if force else None  # None: tqdm draws on a terminal only
        self._bar: Any = None

    def __call__(self, done: int, total: int) -> None:
        if self._bar is None:
            self._bar = tqdm(total=total, initial=self.initial, desc=self.label, unit=self.unit, smoothing=0.1,
                             disable=self.disable, dynamic_ncols=True)
        self._bar.update(done - self._bar.n)
        if done >= total:
            self.close()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

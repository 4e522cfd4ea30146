import os
from collections.abc import Iterator

import pytest

os.environ["MAVLINK20"] = "1"

from ground_stack import Tracker

from support.tiers import starts


@pytest.fixture
@starts("processes")
def tracker() -> Iterator[Tracker]:
    t = Tracker()
    try:
        yield t
    finally:
        t.close()

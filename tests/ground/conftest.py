import os
from collections.abc import Iterator

import pytest

os.environ["MAVLINK20"] = "1"

from ground_stack import Tracker


@pytest.fixture
def tracker() -> Iterator[Tracker]:
    t = Tracker()
    try:
        yield t
    finally:
        t.close()

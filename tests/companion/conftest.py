from __future__ import annotations

from collections.abc import Iterator

import pytest
from companion_stack import Processes

from support.tiers import starts


@pytest.fixture
@starts("processes")
def procs(tmp_path) -> Iterator[Processes]:
    """The test's processes (plant, companion, broker); every one is stopped afterwards, passed or failed."""
    p = Processes(tmp_path)
    try:
        yield p
    finally:
        p.close()

"""The coturn that tests/turn share (tests/turn/coturn_testkit.py)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from coturn_testkit import Coturn, running_coturn


@pytest.fixture(scope="session")
def coturn(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Coturn]:
    with running_coturn(tmp_path_factory.mktemp("coturn")) as server:
        yield server

"""Fixtures of the hil tests: a python-can-remote server on 127.0.0.1 and real flexlink processes."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from hil.bus import RemoteBusServer
from hil_session import RT_PRIORITY, Session


@pytest.fixture
def server() -> Iterator[RemoteBusServer]:
    with RemoteBusServer(rt_priority=RT_PRIORITY) as srv:
        yield srv


@pytest.fixture
def session(server: RemoteBusServer, tmp_path: Path) -> Iterator[Session]:
    s = Session(server, tmp_path)
    yield s
    s.close()

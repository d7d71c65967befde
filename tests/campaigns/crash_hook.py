"""System hook of the crash tests: adds the Crasher test FMU (``crash_fmu/Crasher``) to every run.

The FMU aborts the worker process in doStep at ``crash_time``; the hook arms it (0.05 s) only for
runs whose ``offset`` equals `CRASH_OFFSET`, so exactly those runs crash their worker. The FMU
path comes from ``$FLEXLINK_TEST_CRASHER_FMU`` (built by the test fixture).
"""

from __future__ import annotations

import os
from typing import Any

CRASH_OFFSET = 0.0123
ENV = "FLEXLINK_TEST_CRASHER_FMU"


def add_crasher(system: Any, params: dict[str, Any]) -> None:
    """Add instance ``crasher``; armed when ``params['offset'] == CRASH_OFFSET``."""
    armed = params.get("offset") == CRASH_OFFSET
    system.add_fmu("crasher", os.environ[ENV], start={"crash_time": 0.05 if armed else -1.0})


HANG_OFFSET = 0.0321


def add_hanger(system: Any, params: dict[str, Any]) -> None:
    """Add instance ``crasher`` that hangs in doStep from 0.05 s when ``params['offset'] == HANG_OFFSET``."""
    armed = params.get("offset") == HANG_OFFSET
    system.add_fmu("crasher", os.environ[ENV], start={"hang_time": 0.05 if armed else -1.0})


BROKEN_ENV = "FLEXLINK_TEST_HOOK_BROKEN"


def flaky(system: Any, params: dict[str, Any]) -> None:
    """A hook whose import fails in the workers while ``$FLEXLINK_TEST_HOOK_BROKEN`` is set (as a
    worker environment without the hook's module would), and does nothing otherwise."""
    if os.environ.get(BROKEN_ENV):
        from campaigns.run_one import HookImportError

        raise HookImportError("system_hook 'tests.campaigns.crash_hook:flaky' cannot be imported on this worker "
                              "(ModuleNotFoundError: simulated)")

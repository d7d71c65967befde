"""Test-wide setup: the checkout's packages are importable without installing them, and the
runtime test models of ``tests/fmu_models`` are built on demand (``test_fmu`` fixture)."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# Every master of the suite (and of the processes it starts) requires the C step kernel: a kernel
# that does not build must fail the tests, not fall back to the Python path unseen. Tests of the
# fallback and of the Python path say so themselves (kernel=False, or FLEXLINK_KERNEL=auto).
os.environ.setdefault("FLEXLINK_KERNEL", "on")

#: The runtime test models (not shipped in the package): BouncingBall, Stair, StateSpace, ...
TEST_MODELS_DIR = Path(__file__).resolve().parent / "fmu_models"


@pytest.fixture(scope="session")
def test_fmu(tmp_path_factory: pytest.TempPathFactory) -> Callable[[str, int], Path]:
    """``test_fmu(name, fmi)`` -> the ``.fmu`` of ``tests/fmu_models/<name>`` for FMI ``fmi``.

    Each (name, fmi) is built once per session (``fmus.build.build_fmu`` with
    ``models_dir=tests/fmu_models``) into a temporary folder.
    """
    from fmus.build import build_fmu

    out = tmp_path_factory.mktemp("test-fmus")
    cache: dict[tuple[str, int], Path] = {}

    def build(name: str, fmi: int) -> Path:
        key = (name, fmi)
        if key not in cache:
            cache[key] = build_fmu(name, fmi, out, models_dir=TEST_MODELS_DIR)
        return cache[key]

    return build


@pytest.fixture(scope="session")
def ecospy_module():
    """The ecospy module (the independent master ecos), or a skip that names what is missing.

    ecospy loads a shared library that needs Debian's libtbb12: without it ``import ecospy``
    raises OSError, which is a missing system package, not a failure of ours.
    """
    try:
        import ecospy
    except ImportError:
        pytest.skip("ecospy is not installed (it is in the [test] extra)")
    except OSError as exc:
        pytest.skip(f"ecospy cannot load its library ({exc}): install Debian's libtbb12 "
                    "(apt-get install libtbb12; .ci/run does)")
    return ecospy

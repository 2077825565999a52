"""Shared fixtures: where the real data lives (``../shared/data`` beside the checkout).

Tolerances (what is bit for bit, what within bounds, ``-m numerics``): ``tests/README.md``.
"""

import atexit
import os
import sys
from pathlib import Path

import pytest

SHARED_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.fail(f"real data not found at {SHARED_DATA}: put shared/ beside the checkout")
    return SHARED_DATA


def pytest_configure(config: pytest.Config) -> None:
    """Silence what the interpreter prints at exit, after pytest's summary line.

    nanobind reports the OMPL objects still alive at interpreter shutdown ("leaked"
    lines) from every process that planned (each xdist worker too); they say nothing about
    the tests. ``atexit`` runs after pytest has restored the real stderr and before the
    modules are torn down.
    """
    atexit.register(_silence_stderr)


def _silence_stderr() -> None:
    sys.stderr.flush()
    os.dup2(os.open(os.devnull, os.O_WRONLY), 2)

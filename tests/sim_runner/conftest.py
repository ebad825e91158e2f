"""Fixtures of the harness's tests: the test double of habitat_sim."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

FAKES = Path(__file__).resolve().parents[1] / "fakes"


@pytest.fixture(scope="module")
def habitat_sim() -> Iterator[object]:
    """tests/fakes/habitat_sim (a test double: habitat-sim itself installs only with conda) as
    habitat_sim, for the requesting module only."""
    sys.path.insert(0, str(FAKES))
    try:
        import habitat_sim

        assert habitat_sim.__version__.endswith("-fake")
        yield habitat_sim
    finally:
        sys.path.remove(str(FAKES))
        for name in [m for m in sys.modules if m.split(".")[0] == "habitat_sim"]:
            del sys.modules[name]

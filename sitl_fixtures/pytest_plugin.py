"""Pytest fixtures for the fake PX4 autopilot: ``fake_px4`` and ``fake_px4_factory``.

Installing the package enables them in any project's tests (a ``pytest11`` entry point; see
docs/integrators.md); ``pytest -p no:sitl_fixtures.pytest_plugin`` turns them off. Each fake
binds a free UDP port on 127.0.0.1, so tests can run side by side.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import pytest

from sitl_fixtures.fake_px4 import FakePX4, FakePX4Config


@pytest.fixture
def fake_px4_factory() -> Iterator[Callable[..., FakePX4]]:
    """A callable taking FakePX4Config fields as keywords; returns a started fake, all stopped at teardown."""
    started: list[FakePX4] = []

    def make(**kwargs: Any) -> FakePX4:
        kwargs.setdefault("listen", "udp://127.0.0.1:0")
        px4 = FakePX4(FakePX4Config(**kwargs)).start()
        started.append(px4)
        return px4

    yield make
    for px4 in started:
        px4.stop()


@pytest.fixture
def fake_px4(fake_px4_factory: Callable[..., FakePX4]) -> FakePX4:
    """A fake PX4 with default settings on a free port, stopped after the test."""
    return fake_px4_factory()

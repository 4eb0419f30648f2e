"""Options of the test suite (``--update-refs`` regenerates the golden recordings on purpose) and
the fixtures many modules share: a vehicle of each persona on a manual clock (``tests.sim``)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from tests.sim import SimVehicle


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--update-refs",
        action="store_true",
        help="regenerate the golden recordings in recordings/ from their scenario files, then check them",
    )


@pytest.fixture
def update_refs(request: pytest.FixtureRequest) -> bool:
    return bool(request.config.getoption("--update-refs"))


def _sim(persona: str) -> Iterator[SimVehicle]:
    from tests.sim import SimVehicle  # here, not at collection: most modules need no vehicle

    sim = SimVehicle(persona)
    yield sim
    sim.close()


@pytest.fixture
def px4() -> Iterator[SimVehicle]:
    yield from _sim("px4")


@pytest.fixture
def ardupilot() -> Iterator[SimVehicle]:
    yield from _sim("ardupilot")

"""Options of the test suite: ``--update-refs`` regenerates the golden recordings on purpose."""

from __future__ import annotations

import pytest


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--update-refs",
        action="store_true",
        help="regenerate the golden recordings in recordings/ from their scenario files, then check them",
    )


@pytest.fixture
def update_refs(request: pytest.FixtureRequest) -> bool:
    return bool(request.config.getoption("--update-refs"))

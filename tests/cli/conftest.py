"""The bad-input suites' data: the authors' folder where it is, and always a synthetic one.

``world`` runs each case twice, once with ``../shared/data/giraf`` (skipped where it is absent)
and once with the stand-in :mod:`synthetic_giraf` makes, so a clone without the authors' data
still checks every bad-input path, and CI checks that the stand-in does.
"""

from __future__ import annotations

import pytest
from cli_cases import X
from synthetic_giraf import World, make_world


@pytest.fixture(scope="session", params=["giraf", "synthetic"])
def world(request, tmp_path_factory) -> World:
    if request.param == "giraf":
        return World(request.getfixturevalue("giraf"), X, False)  # skips, saying why, where it is absent
    return make_world(tmp_path_factory.mktemp("world"))

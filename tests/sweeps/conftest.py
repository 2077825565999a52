"""What the sweep tests share: a saved room world and a cost-map cache."""

from __future__ import annotations

import pytest
from helpers import box_world


@pytest.fixture(scope="module")
def room_file(tmp_path_factory):
    return box_world().save(tmp_path_factory.mktemp("room") / "room.yaml")


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("cache")

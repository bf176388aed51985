"""Integration tests share one small reachability map, cached in the session's temp dir (not ~/.cache)."""
from __future__ import annotations

import os

import pytest

SMALL_WORKSPACE = {"workspace": {"n_samples": 20000}}


@pytest.fixture(scope="session", autouse=True)
def _cache_dir(tmp_path_factory):
    old = os.environ.get("BLIGHTSCOUT_CACHE_DIR")
    os.environ["BLIGHTSCOUT_CACHE_DIR"] = str(tmp_path_factory.mktemp("cache"))
    yield
    if old is None:
        os.environ.pop("BLIGHTSCOUT_CACHE_DIR", None)
    else:
        os.environ["BLIGHTSCOUT_CACHE_DIR"] = old

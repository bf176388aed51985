"""bus/heap.py: glibc's malloc thresholds set once per process, and left alone when the environment sets them."""
from __future__ import annotations

import platform

import pytest

from bus import heap


@pytest.fixture
def fresh(monkeypatch):
    monkeypatch.setattr(heap, "_done", False)
    monkeypatch.delenv("MALLOC_MMAP_THRESHOLD_", raising=False)
    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_", raising=False)
    return monkeypatch


def test_the_environment_wins(fresh):
    fresh.setenv("MALLOC_TRIM_THRESHOLD_", "1000000")
    assert heap.keep_large_blocks() is False
    assert heap.keep_large_blocks() is True        # once per process: the second call does nothing


@pytest.mark.skipif(platform.system() != "Linux" or platform.libc_ver()[0] != "glibc", reason="glibc only")
def test_glibc_takes_the_thresholds(fresh):
    assert heap.keep_large_blocks() is True

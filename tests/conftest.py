"""Fixtures shared by test files."""

from __future__ import annotations

import importlib
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.fixture
def benchmark_module(monkeypatch):
    """A function that imports a module of benchmarks/ by name (the folder is on sys.path for
    the test, as when a benchmark script runs)."""
    monkeypatch.syspath_prepend(str(BENCHMARKS))
    return importlib.import_module

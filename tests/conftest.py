"""Shared fixtures: paths and the demo scenario."""
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def repo() -> Path:
    return REPO


@pytest.fixture(scope="session")
def demo_path() -> Path:
    return REPO / "scenarios" / "demo.yaml"

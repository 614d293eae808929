"""Shared fixtures: the shipped configuration and small, fast variants of it."""

from __future__ import annotations

from pathlib import Path

import pytest

from rig.config import load_config

REPO = Path(__file__).resolve().parent.parent
CONFIGS = REPO / "configs"


@pytest.fixture(scope="session")
def mock_config():
    return load_config(CONFIGS / "mock.toml")


@pytest.fixture
def configs_dir() -> Path:
    return CONFIGS

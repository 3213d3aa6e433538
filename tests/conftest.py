"""Shared fixtures: paths to the repository's samples and the shared reference material."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "samples"
# CI and every developer have the project's shared/ folder beside the checkout (shared/README.md)
SHARED = ROOT.parent / "shared"


@pytest.fixture
def samples_dir() -> Path:
    return SAMPLES


@pytest.fixture
def shared_dir() -> Path:
    if not SHARED.is_dir():
        pytest.fail(f"the shared reference folder is expected at {SHARED}")
    return SHARED

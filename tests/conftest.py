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


@pytest.fixture(scope="session")
def mission_run(tmp_path_factory):
    """One default four-orbit SA-203 mission, downlinked and recorded (lvdc simulate), and its archive."""
    from lvdc.archive.build import build_archive
    from lvdc.mission import run_mission

    root = tmp_path_factory.mktemp("mission")
    summary = run_mission(root / "run", orbits=4, seed=0)
    manifest = build_archive([root / "run" / "recordings"], root / "archive", mission="SA-203")
    return root, summary, manifest

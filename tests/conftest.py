"""Shared fixtures: paths to the repository's samples and the reference data copied into tests/data."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

# CI runs the property tests on the same examples every time (a submission lands or not on its own
# merits, never on a draw); a developer's run explores new ones, and a failure it finds is pinned
# with @example (tests/test_reader_trust.py has two)
settings.register_profile("ci", derandomize=True)
if os.environ.get("CI"):
    settings.load_profile("ci")

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "samples"
# reference data the tests check against, copied into the repository so a plain clone is self-contained
# (tests/data/README.md says where each file came from)
DATA = ROOT / "tests" / "data"


@pytest.fixture
def samples_dir() -> Path:
    return SAMPLES


@pytest.fixture
def data_dir() -> Path:
    return DATA


@pytest.fixture(scope="session")
def mission_run(tmp_path_factory):
    """One default four-orbit SA-203 mission, downlinked and recorded (lvdc simulate), and its archive."""
    from lvdc.archive.build import build_archive
    from lvdc.simulator.pipeline import run_mission

    root = tmp_path_factory.mktemp("mission")
    summary = run_mission(root / "run", orbits=4, seed=0)
    manifest = build_archive([root / "run" / "recordings"], root / "archive", mission="SA-203")
    return root, summary, manifest

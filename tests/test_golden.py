"""``lvdc demo`` writes the same data before and after a renovation (issue 14, "How to land it").

The digest (tests/golden.py) of a fresh demo folder is compared with tests/data/demo_golden.json,
made by ``python tests/golden.py DIR`` at the commit before the renovation. A change that means to
change behaviour regenerates the file and says why in its commit.
"""

from __future__ import annotations

import json

import golden

from conftest import DATA


def test_the_demo_writes_what_it_wrote_before(tmp_path):
    from lvdc.mission import run_demo

    got = golden.digest(tmp_path, run_demo(tmp_path))
    want = json.loads((DATA / "demo_golden.json").read_text())
    assert got["demo"] == want["demo"]
    assert got["manifest"] == want["manifest"]
    changed = sorted(k for k in set(got["files"]) | set(want["files"]) if got["files"].get(k) != want["files"].get(k))
    assert not changed
    assert got["mcap"] == want["mcap"]

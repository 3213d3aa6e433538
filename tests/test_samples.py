"""The committed samples are exactly what samples/make_samples.py makes (deterministic)."""

from __future__ import annotations

import subprocess
import sys


def test_make_samples_regenerates_the_committed_files(tmp_path, samples_dir):
    subprocess.run([sys.executable, str(samples_dir / "make_samples.py"), str(tmp_path)], check=True,
                   capture_output=True)
    for name in ("sa203-bda-clean.lvdc", "sa203-bda-clean.json", "sa203-bda-damaged.lvdc",
                 "sa203-bda-damaged.json"):
        assert (tmp_path / name).read_bytes() == (samples_dir / name).read_bytes(), name

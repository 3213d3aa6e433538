"""lvdc._files: the one atomic writer (DESIGN.md invariant 4)."""

import os
import stat

import pytest

from lvdc._files import atomic_file, atomic_path, atomic_write_bytes, atomic_write_text
from lvdc.errors import ArchiveError


def test_writes_whole_and_follows_the_umask(tmp_path):
    old = os.umask(0o027)
    try:
        p = atomic_write_text(tmp_path / "a.json", "{}\n")
        q = atomic_write_bytes(tmp_path / "b.bin", b"\x00\x01")
    finally:
        os.umask(old)
    assert p.read_text() == "{}\n" and q.read_bytes() == b"\x00\x01"
    assert stat.S_IMODE(p.stat().st_mode) == 0o640  # 0o666 & ~umask, not mkstemp's 0o600
    assert sorted(x.name for x in tmp_path.iterdir()) == ["a.json", "b.bin"]


def test_failure_keeps_the_old_file_and_no_temporary(tmp_path):
    p = tmp_path / "out.txt"
    p.write_text("old\n")
    with pytest.raises(RuntimeError):
        with atomic_file(p, "w") as f:
            f.write("half")
            raise RuntimeError("interrupted")
    with pytest.raises(RuntimeError):
        with atomic_path(p) as tmp:
            tmp.write_text("half")
            raise RuntimeError("interrupted")
    assert p.read_text() == "old\n"
    assert [x.name for x in tmp_path.iterdir()] == ["out.txt"]


def test_an_unwritable_path_is_an_archive_error_naming_it(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder\n")
    with pytest.raises(ArchiveError, match="cannot write .*a-file/x.txt: Not a directory"):
        atomic_write_text(blocker / "x.txt", "x")
    with pytest.raises(ArchiveError, match="a-file/y.bin"):
        with atomic_path(blocker / "y.bin") as tmp:
            tmp.write_bytes(b"x")

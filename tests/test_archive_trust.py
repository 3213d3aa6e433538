"""Archive trust (issue 12): the output folder, names that become paths, values at their own time,
sample and receipt times, every received word per pass, the yaLVDC time reference, progress steps."""

from __future__ import annotations

import errno
import json
import time
import zlib
import os
import stat
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from decode_fixtures import D, lvdc_stream, write_pass
from lvdc.archive.build import LOCK_SUFFIX, MARKER, build_archive, build_archive_from_pio
from lvdc.errors import ArchiveError, UnsafeNameError

ms_ns = 1_000_000


@pytest.fixture(scope="module")
def passes(tmp_path_factory):
    """BDA 0-200 s and CYI 150-300 s (overlap 150-200 s, CYI's clock +7 ms)."""
    root = tmp_path_factory.mktemp("trust-passes")
    sent = lvdc_stream(0.0, 300.0)
    write_pass(root / "bda.lvdc", sent, "BDA", 0.0, 200.0)
    write_pass(root / "cyi.lvdc", sent, "CYI", 150.0, 300.0, clock_offset_ns=7 * ms_ns)
    return root, sent


def _tree(p: Path) -> dict[str, bytes]:
    return {str(q.relative_to(p)): q.read_bytes() for q in sorted(p.rglob("*")) if q.is_file()}


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


# 1. the output folder ------------------------------------------------------------------------------

def test_a_folder_that_is_not_an_archive_is_refused_and_untouched(passes, tmp_path):
    root, _ = passes
    out = tmp_path / "thesis"
    out.mkdir()
    (out / "thesis.tex").write_text("four years of work")
    (out / "truth.parquet").write_bytes(b"PAR1")
    before = _tree(out)
    with pytest.raises(ArchiveError, match="not an lvdc archive"):
        build_archive([root], out)
    assert _tree(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["thesis"]


def test_an_output_holding_or_inside_an_input_is_refused(passes, tmp_path):
    root, _ = passes
    run = tmp_path / "run"
    (run / "recordings").mkdir(parents=True)
    for f in root.glob("*.lvdc"):
        (run / "recordings" / f.name).write_bytes(f.read_bytes())
    before = _tree(run)
    with pytest.raises(ArchiveError, match="input"):
        build_archive([run / "recordings"], run)  # lvdc decode RUN/recordings --out RUN
    with pytest.raises(ArchiveError, match="input"):
        build_archive([run / "recordings"], run / "recordings" / "archive")
    with pytest.raises(ArchiveError, match="input"):
        build_archive([run / "recordings" / "bda.lvdc"], run / "recordings")
    assert _tree(run) == before


def test_an_archive_is_replaced_only_with_overwrite_and_only_what_lvdc_wrote(passes, tmp_path):
    root, _ = passes
    out = tmp_path / "arch"
    build_archive([root / "bda.lvdc"], out)
    assert (out / MARKER).is_file()
    first = (out / "manifest.json").read_text()
    with pytest.raises(ArchiveError, match="overwrite"):
        build_archive([root], out)
    assert (out / "manifest.json").read_text() == first
    (out / "notes.txt").write_text("mine")
    m = build_archive([root], out, overwrite=True)
    assert len(m["passes"]) == 2 and (out / "notes.txt").read_text() == "mine"
    assert not [p for p in tmp_path.iterdir() if p.name != "arch"]
    assert not [p for p in out.iterdir() if p.name.startswith(".lvdc-") and p.name != MARKER]


def test_out_dot_and_umask(passes, tmp_path, monkeypatch):
    root, _ = passes
    here = tmp_path / "here"
    here.mkdir()
    monkeypatch.chdir(here)
    old = os.umask(0o022)
    try:
        m = build_archive([root], ".")
    finally:
        os.umask(old)
    assert m["status"] == "clean" and (here / "manifest.json").is_file()
    assert not [p for p in tmp_path.iterdir() if p.name != "here"]
    new = tmp_path / "new"
    old = os.umask(0o027)
    try:
        build_archive([root], new)
    finally:
        os.umask(old)
    assert stat.S_IMODE(new.stat().st_mode) == 0o750
    for p in new.rglob("*"):
        assert stat.S_IMODE(p.stat().st_mode) == (0o750 if p.is_dir() else 0o640), p


def test_leftovers_of_dead_writers_are_removed_and_others_kept(passes, tmp_path):
    root, _ = passes
    dead = _dead_pid()
    stale = tmp_path / f".lvdc-tmp.arch.{dead}.deadbeef"
    stale.mkdir()
    (stale / ".lvdc-writer").write_text(json.dumps({"pid": dead, "host": os.uname().nodename}))
    (stale / "half.parquet").write_bytes(b"PAR1")
    alive = tmp_path / f".lvdc-tmp.arch.{os.getpid()}.cafecafe"
    alive.mkdir()
    (alive / ".lvdc-writer").write_text(json.dumps({"pid": os.getpid(), "host": os.uname().nodename}))
    foreign = tmp_path / ".lvdc-tmp.arch.1.notours"  # no marker: not lvdc's, never removed
    foreign.mkdir()
    build_archive([root], tmp_path / "arch")
    assert not stale.exists() and alive.exists() and foreign.exists()


def test_a_dead_writers_temporary_file_is_removed_only_when_idle(passes, tmp_path):
    """A temporary file's name holds no host: a writer on another machine of a shared folder looks
    dead here, so only a file idle for an hour is taken for a leftover."""
    root, _ = passes
    dead = _dead_pid()
    old = tmp_path / f".arch.parquet.{dead}.0badf00d.lvdc-tmp"
    fresh = tmp_path / f".arch.mcap.{dead}.0badcafe.lvdc-tmp"
    for p in (old, fresh):
        p.write_bytes(b"half")
    two_hours_ago = time.time() - 7200
    os.utime(old, (two_hours_ago, two_hours_ago))
    build_archive([root], tmp_path / "arch")
    assert not old.exists() and fresh.exists()


def test_a_live_lock_refuses_and_a_stale_lock_is_taken_over(passes, tmp_path):
    root, _ = passes
    out = tmp_path / "arch"
    lock = tmp_path / f".arch{LOCK_SUFFIX}"
    lock.write_text(json.dumps({"pid": os.getpid(), "host": os.uname().nodename}))
    with pytest.raises(ArchiveError, match="another decode is writing"):
        build_archive([root], out)
    assert not out.exists()
    lock.write_text(json.dumps({"pid": _dead_pid(), "host": os.uname().nodename}))
    build_archive([root], out)
    assert (out / "manifest.json").is_file() and not lock.exists()


def test_a_live_lock_is_never_taken_while_a_stale_view_of_it_is_cleared(tmp_path, monkeypatch):
    """Three takers (session 5's finding): B holds the lock; A had read the lock when it was a dead
    writer's, so it clears it as stale; C tries meanwhile. B's lock must survive and neither A nor C
    may hold it while B does (two decodes writing one folder at once)."""
    from lvdc.archive import build

    out = tmp_path / "arch"
    lock = tmp_path / f".arch{LOCK_SUFFIX}"
    b = build._Target(out, [], overwrite=False)
    b._lock()  # B: a live decode's lock
    try:
        dead = {"pid": _dead_pid(), "host": os.uname().nodename}
        real_read, real_rename = build._read_json, os.rename
        stale_view = [dead]  # A's first look at the lock: the dead writer's, before B took it over

        def read_json(path):
            return stale_view.pop() if stale_view and Path(path) == lock else real_read(path)

        c_result = []

        def rename(src, dst, *a, **k):
            real_rename(src, dst, *a, **k)
            if Path(src) == lock:  # C comes while A holds what it moved aside
                c = build._Target(out, [], overwrite=False)
                try:
                    c._lock()
                    c_result.append("took the lock")
                    c._unlock()
                except ArchiveError:
                    c_result.append("refused")

        monkeypatch.setattr(build, "_read_json", read_json)
        monkeypatch.setattr(build.os, "rename", rename)
        a = build._Target(out, [], overwrite=False)
        with pytest.raises(ArchiveError, match="another decode is writing"):
            a._lock()
        monkeypatch.undo()
        assert c_result in ([], ["refused"])
        c = build._Target(out, [], overwrite=False)
        with pytest.raises(ArchiveError, match="another decode is writing"):
            c._lock()  # and later still: B holds it
        assert lock.is_file() and json.loads(lock.read_text())["pid"] == os.getpid()
    finally:
        b._unlock()
    assert not lock.exists()
    a = build._Target(out, [], overwrite=False)
    a._lock()  # released: the next decode takes it
    a._unlock()


def test_a_killed_decodes_lock_is_taken_and_a_lock_name_that_is_not_lvdcs_is_left_alone(tmp_path):
    """The lock is a flock the kernel drops with its process: a decode killed with SIGKILL leaves
    a lock the next one takes; a symbolic link or a user's own file in the lock's place is never
    followed, truncated or removed."""
    from lvdc.archive import build

    out = tmp_path / "arch"
    lock = tmp_path / f".arch{LOCK_SUFFIX}"
    code = ("import sys, time; from lvdc.archive.build import _Target; t = _Target(sys.argv[1], [], False); "
            "t._lock(); print('held', flush=True); time.sleep(60)")
    child = subprocess.Popen([sys.executable, "-c", code, str(out)], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "held"
        with pytest.raises(ArchiveError, match=f"process {child.pid} "):
            build._Target(out, [], overwrite=False)._lock()
    finally:
        child.kill()
        child.wait()
        child.stdout.close()
    assert json.loads(lock.read_text())["pid"] == child.pid  # left by the killed decode
    t = build._Target(out, [], overwrite=False)
    t._lock()
    assert json.loads(lock.read_text())["pid"] == os.getpid()
    t._unlock()
    assert not lock.exists()

    mine = tmp_path / "precious.txt"
    mine.write_text("keep me")
    lock.symlink_to(mine)
    with pytest.raises(ArchiveError, match="cannot take the lock"):
        build._Target(out, [], overwrite=False)._lock()
    assert mine.read_text() == "keep me" and lock.is_symlink()
    lock.unlink()
    lock.write_text("notes of mine, not a lock")
    with pytest.raises(ArchiveError, match="another decode is writing"):
        build._Target(out, [], overwrite=False)._lock()
    assert lock.read_text() == "notes of mine, not a lock"


def test_concurrent_decodes_into_one_folder(passes, tmp_path):
    root, _ = passes
    out = tmp_path / "arch"
    started, release = threading.Event(), threading.Event()
    result = {}

    def slow(done, total, step):
        started.set()
        release.wait(30)

    def first():
        result["m"] = build_archive([root], out, progress=slow, workers=1)

    t = threading.Thread(target=first)
    t.start()
    assert started.wait(30)
    try:
        with pytest.raises(ArchiveError, match="another decode is writing"):
            build_archive([root], out)
    finally:
        release.set()
        t.join()
    assert result["m"]["reconciles"] and json.loads((out / "manifest.json").read_text())["reconciles"]


def test_output_under_a_file_or_unwritable_is_one_clear_error(passes, tmp_path, monkeypatch):
    root, _ = passes
    f = tmp_path / "afile"
    f.write_text("x")
    with pytest.raises(ArchiveError, match="afile"):
        build_archive([root], f / "arch")
    with pytest.raises(ArchiveError, match="not a folder"):
        build_archive([root], f)
    assert f.read_text() == "x"
    (tmp_path / "link").symlink_to(tmp_path / "nowhere")
    with pytest.raises(ArchiveError, match="symbolic link"):
        build_archive([root], tmp_path / "link")
    assert (tmp_path / "link").is_symlink()
    ro = tmp_path / "ro"
    ro.mkdir()
    real_open = os.open

    def denied(path, flags, *a, **k):  # as if ro were read-only (the tests may run as root)
        if str(path).startswith(str(ro)):
            raise PermissionError(errno.EACCES, "Permission denied", str(path))
        return real_open(path, flags, *a, **k)

    monkeypatch.setattr(os, "open", denied)
    with pytest.raises(ArchiveError, match="Permission denied"):
        build_archive([root], ro / "arch")
    assert list(ro.iterdir()) == []


def test_a_full_disk_leaves_the_old_archive(passes, tmp_path, monkeypatch):
    root, _ = passes
    out = tmp_path / "arch"
    build_archive([root / "bda.lvdc"], out)
    before = _tree(out)

    def full(self, *a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(pq.ParquetWriter, "write_table", full)
    with pytest.raises(ArchiveError, match="No space left"):
        build_archive([root], out, overwrite=True)
    assert _tree(out) == before
    assert not [p for p in tmp_path.iterdir() if p.name != "arch"]
    assert not [p for p in out.iterdir() if p.name.startswith(".lvdc-tmp")]


# 2. names that become paths ------------------------------------------------------------------------

UNSAFE = ["../evil", "../../evil", "/abs/evil", "a\x00b", "a/b", "a\\b", "..", "x" * 300]


@pytest.mark.parametrize("name", UNSAFE)
def test_an_unsafe_mission_argument_is_refused_before_anything_is_written(passes, tmp_path, name):
    root, _ = passes
    with pytest.raises(UnsafeNameError, match="mission"):
        build_archive([root], tmp_path / "arch", mission=name)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name", UNSAFE)
def test_an_unsafe_mission_in_a_recording_is_an_issue_row_and_a_fallback(tmp_path, name):
    from lvdc.telemetry.recording import RecordingHeader, frames_for_words, pack_frames
    from lvdc.telemetry.words import pack_telemetry_words
    from decode_fixtures import GRR_NS

    rec = tmp_path / "deep" / "in" / "rec"
    rec.mkdir(parents=True)
    for station, t0 in (("BDA", 0.0), ("../", 100.0)):
        sent = lvdc_stream(t0, t0 + 60.0)
        t = GRR_NS + np.rint(sent.t_grr_s * 1e9).astype(np.int64)
        h = RecordingHeader(station="ODD" if station == "../" else station, acquisition_ns=int(t[0]),
                            dictionary_name=D.name, dictionary_sha256=D.sha256, slots_per_frame=16,
                            metadata={"mission": name, "grr_utc_ns": GRR_NS})
        counter, times, grid = frames_for_words(h, t, pack_telemetry_words(sent.id_code, sent.bits),
                                                start_ns=int(t[0]))
        head = bytearray(h.pack())
        if station == "../":  # lvdc never writes such a header: craft its station field, CRC kept valid
            head[14:18] = b"../ "
            head[-4:] = zlib.crc32(bytes(head[:-4])).to_bytes(4, "big")
        fname = "bda.lvdc" if station == "BDA" else "odd.lvdc"
        (rec / fname).write_bytes(bytes(head) + pack_frames(h, counter, times, grid))
    out = tmp_path / "deep" / "in" / "out"
    m = build_archive([rec], out)
    assert m["mission"] == "unknown"
    iss = pd.read_parquet(out / "issues")
    unsafe = iss[iss.kind == "unsafe_name"]
    assert any("mission" in d for d in unsafe.detail)
    # a station code that cannot be a path makes the header unreadable (FORMAT.md section 2): the
    # recording is refused whole, named in the manifest and the issues
    assert [u["file"] for u in m["unreadable"]] == [str(rec / "odd.lvdc")] and "station" in m["unreadable"][0]["error"]
    assert set(iss[iss.kind == "unreadable"].file) == {str(rec / "odd.lvdc")}
    allowed = {rec.resolve(), out.resolve()}
    for p in tmp_path.rglob("*"):
        if p.is_file():
            assert any(a in p.resolve().parents for a in allowed), p
    assert {p.name for p in (out / "samples" / "mission=unknown").iterdir()} == {"station=BDA"}


# 3. wide tables: every value at its own time -------------------------------------------------------

def _group_values(archive: Path) -> pd.DataFrame:
    groups = {m.group for m in D}
    rows = []
    for g in sorted(groups):
        gdir = archive / "groups" / g
        if not gdir.exists():
            continue
        for f in gdir.rglob("*.parquet"):
            t = pq.read_table(f)
            pid = t.column("pass_id").cast(pa.string()).to_numpy(zero_copy_only=False)
            for m in D:
                if m.group != g or m.name not in t.column_names:
                    continue
                v, tt = t.column(m.name), t.column(f"{m.name}_time")
                assert v.null_count == tt.null_count  # a value always has its time, a null has none
                vals = v.to_numpy(zero_copy_only=False)
                ok = v.is_valid().to_numpy(zero_copy_only=False)
                rows.append(pd.DataFrame({"name": m.name, "value": vals[ok],
                                          "t_ns": tt.cast(pa.int64()).to_numpy(zero_copy_only=False)[ok],
                                          "t_grr_s": t.column(f"{m.name}_t_grr_s").to_numpy(zero_copy_only=False)[ok],
                                          # a station's small passes share a file: the column says
                                          "pass_id": pid[ok]}))
    return pd.concat(rows, ignore_index=True)


def test_every_realtime_sample_is_in_its_group_table_at_its_own_time(passes, tmp_path):
    root, _ = passes
    out = tmp_path / "arch"
    build_archive([root], out)
    s = pd.read_parquet(out / "samples")
    s = s[(s.source == "realtime") & s.name.isin([m.name for m in D])]
    g = _group_values(out)
    key = ["name", "t_ns", "value"]
    s2 = pd.DataFrame({"name": s.name.astype(str), "t_ns": s.time.astype("int64"), "value": s.value})
    a = s2.sort_values(key).reset_index(drop=True)
    b = g[key].sort_values(key).reset_index(drop=True)
    assert len(a) == len(b)  # every real-time sample, once
    pd.testing.assert_frame_equal(a, b, check_dtype=False)
    key = ["name", "t_ns", "pass_id"]  # and in the wide table of the pass it was taken from
    s3 = s2.assign(pass_id=s.pass_id.astype(str).to_numpy()).sort_values(key).reset_index(drop=True)
    pd.testing.assert_frame_equal(s3[key], g[key].sort_values(key).reset_index(drop=True), check_dtype=False)
    nav = pq.read_table(next((out / "groups" / "navigation").rglob("*.parquet")))
    assert {"row", "cycle", "row_time", "row_t_grr_s", "XS", "XS_time", "XS_t_grr_s"} <= set(nav.column_names)
    # within a row each quantity appears once, and the row starts at its earliest value
    times = np.stack([nav.column(f"{n}_time").cast(pa.int64()).fill_null(np.iinfo(np.int64).max).to_numpy()
                      for n in ("XS", "YS", "ZS", "XDS")])
    assert np.array_equal(times.min(axis=0), nav.column("row_time").cast(pa.int64()).to_numpy())


def test_empty_cells_are_null_not_nan(tmp_path):
    from types import SimpleNamespace

    from lvdc.archive.parquet import WideWriter
    from lvdc.decoders.decode import SampleBatch

    info = SimpleNamespace(station="BDA", index=0, pass_id="BDA-00")
    w = WideWriter(tmp_path, "SA-203", info, D)
    names = ["XS", "YS", "XS", "XDS", "YS"]  # XS repeats: a second row starts at the second XS
    ids = np.array([D[n].id_code for n in names], np.uint16)
    t = np.arange(5, dtype=np.int64) * 10**9
    w.add(SampleBatch(info=info, time_ns=t, t_grr_s=t / 1e9, id_code=ids, data_bits=np.zeros(5, np.uint32),
                      value=np.arange(5.0), quality=np.zeros(5, np.uint8), frame=np.zeros(5, np.int64),
                      byte_offset=np.arange(5, dtype=np.int64)))
    (p,) = w.close()
    tab = pq.read_table(p)
    assert tab.column("XS").to_pylist() == [0.0, 2.0]
    assert tab.column("YS").to_pylist() == [1.0, 4.0]
    assert tab.column("XDS").to_pylist() == [None, 3.0]
    assert tab.column("ZS").to_pylist() == [None, None]
    assert tab.column("XDS_t_grr_s").to_pylist() == [None, 3.0]
    assert tab.column("row_t_grr_s").to_pylist() == [0.0, 2.0]


# 4. sample time and receipt time -------------------------------------------------------------------

def test_samples_have_sample_time_and_receipt_time(passes, tmp_path):
    root, _ = passes
    out = tmp_path / "arch"
    build_archive([root], out)
    f = next((out / "samples").rglob("*.parquet"))
    schema = pq.read_schema(f)
    assert b"sample time" in schema.field("time").metadata[b"description"]
    assert b"receipt" in schema.field("receipt_time").metadata[b"description"]
    s = pd.read_parquet(out / "samples")
    rt = s[s.source == "realtime"]
    assert (rt.receipt_time == rt.time).all()


def test_reconstructed_samples_are_at_their_tick_time_with_receipt_null_or_later(mission_run):
    root, _, _ = mission_run
    s = pd.read_parquet(root / "archive" / "samples")
    c = s[s.source == "compressed"]
    assert len(c)
    has = c.receipt_time.notna()
    assert (c.receipt_time[has] >= c.time[has]).all()


# 5. every received word per pass; quarantine -------------------------------------------------------

def test_every_word_a_pass_received_is_in_its_samples_or_duplicates_file(passes, tmp_path):
    """A pass's received words are its samples/ file and its duplicates/ file (the copies of words
    samples/ keeps from another pass): nothing the station recorded is lost to the duplicate rule."""
    root, sent = passes
    out = tmp_path / "arch"
    m = build_archive([root], out)
    by = {p["station"]: p for p in m["passes"]}
    for st, p in by.items():
        samples = pd.read_parquet(out / "samples" / "mission=SA-203" / f"station={st}" / f"{p['pass_id']}.parquet")
        assert len(samples) == p["samples"]
        f = out / "duplicates" / "mission=SA-203" / f"station={st}" / f"{p['pass_id']}.parquet"
        dups = pd.read_parquet(f) if f.exists() else samples.iloc[:0]
        assert len(dups) == p["words_dropped_duplicate_received"]
        assert len(samples) + len(dups) == p["received_words"]
        assert not set(dups.byte_offset) & set(samples.byte_offset)  # the same pass never has both copies
    # each duplicate copy stands beside the other pass's sample of the same word
    cyi = pd.read_parquet(out / "duplicates" / "mission=SA-203" / "station=CYI")
    kept = pd.read_parquet(out / "samples", filters=[("station", "!=", "CYI")])
    pairs = cyi.merge(kept, on=["id_octal", "raw"], suffixes=("_dup", "_kept"))
    close = (pairs.t_grr_s_dup - pairs.t_grr_s_kept).abs() <= 3 * 4.166667e-3
    assert pairs[close].drop_duplicates(["byte_offset_dup"]).shape[0] == len(cyi)
    assert by["CYI"]["words_dropped_duplicate_received"] > 0
    assert m["totals"]["received_words"] == sum(p["samples"] + p["words_dropped_duplicate_received"]
                                                for p in m["passes"])


def test_quarantined_words_go_to_the_quarantine_table(samples_dir, tmp_path):
    """samples/sa203-bda-damaged.lvdc: frame 5 (CRC failed, in step) and frame 31 (37 bytes inserted)
    are quarantined word by word (docs/dev/trust.md section 1), each row with its own 5 bytes."""
    src = samples_dir / "sa203-bda-damaged.lvdc"
    m = build_archive([src], tmp_path / "arch")
    q = pd.read_parquet(tmp_path / "arch" / "quarantine")
    assert len(q) == m["totals"]["words_quarantined"] == 50
    assert q.reason.value_counts().to_dict() == {"untimed_frame": 48, "crc_frame": 2}
    data = src.read_bytes()
    assert all(row.raw == data[row.byte_offset:row.byte_offset + 5] for row in q.itertuples())
    assert q[q.reason == "untimed_frame"].receipt_time.isna().all()
    assert q[q.reason == "crc_frame"].receipt_time.notna().all()  # in step: timed from frame 4
    samples = pd.read_parquet(tmp_path / "arch" / "samples")
    assert not set(zip(q.byte_offset, q.pass_id)) & set(zip(samples.byte_offset, samples.pass_id))


# 6. yaLVDC: no fake GRR date -----------------------------------------------------------------------

def test_yalvdc_archive_says_its_time_reference_is_unknown(samples_dir, tmp_path):
    ya = samples_dir / "yalvdc"
    out = tmp_path / "arch"
    m = build_archive_from_pio(ya / "boost.pio.log", ya / "definitions.tsv", out)
    assert m["grr_utc"] is None and m["time_reference"] == "emulator cycles"
    assert json.loads((out / "manifest.json").read_text())["grr_utc"] is None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["arch"]  # no temporary .lvdc left beside it
    assert m["passes"][0]["file"] == str(ya / "boost.pio.log")  # not the temporary recording, now gone
    assert set(pd.read_parquet(out / "issues").file) == {str(ya / "boost.pio.log")}
    m2 = build_archive_from_pio(ya / "boost.pio.log", ya / "definitions.tsv", tmp_path / "a2",
                                epoch_ns=-110_192_812_000_000_000)
    assert m2["grr_utc"].startswith("1966-07-05") and m2["time_reference"] == "utc"


# 7. progress names its step ------------------------------------------------------------------------

def test_progress_names_each_step(passes, tmp_path):
    root, _ = passes
    calls = []
    build_archive([root], tmp_path / "arch", mcap_path=tmp_path / "x.mcap",
                  progress=lambda d, t, step: calls.append((d, t, step)))
    steps = [c[2] for c in calls]
    for s in ("surveying", "matching overlaps", "decoding", "compression dumps", "writing MCAP"):
        assert s in steps
    assert steps.index("surveying") < steps.index("decoding") < steps.index("writing MCAP")
    assert all(0 <= d <= t for d, t, _ in calls)


def test_the_mission_keeps_every_realtime_value_in_its_group_table(mission_run):
    # issue 12: the wide navigation table kept 917 of 8,216 real-time values, at the wrong times
    root, _, _ = mission_run
    out = root / "archive"
    s = pd.read_parquet(out / "samples", columns=["time", "name", "value", "source"])
    s = s[(s.source == "realtime") & s.name.isin([m.name for m in D])]
    g = _group_values(out)
    nav = {m.name for m in D if m.group == "navigation"}
    assert (g.name.isin(nav)).sum() == s.name.isin(nav).sum() > 0
    key = ["name", "t_ns", "value"]
    a = pd.DataFrame({"name": s.name.astype(str), "t_ns": s.time.astype("int64"), "value": s.value})
    pd.testing.assert_frame_equal(a.sort_values(key).reset_index(drop=True),
                                  g[key].sort_values(key).reset_index(drop=True), check_dtype=False)


def test_the_new_tables_read_in_duckdb_and_polars(passes, tmp_path):
    import duckdb
    import polars as pl

    root, _ = passes
    out = tmp_path / "arch"
    m = build_archive([root], out)
    con = duckdb.connect()
    (dup,) = con.execute(f"select count(*) from read_parquet('{out}/duplicates/**/*.parquet', "
                         "hive_partitioning=true)").fetchall()[0]
    assert dup == m["totals"]["words_dropped_duplicate_received"]
    xs, typ = con.execute(f"select count(XS), any_value(typeof(XS_time)) from read_parquet("
                          f"'{out}/groups/navigation/**/*.parquet', hive_partitioning=true)").fetchall()[0]
    assert xs == m["samples_per_quantity"]["XS"] and typ in ("TIMESTAMPTZ_NS", "TIMESTAMP WITH TIME ZONE")
    nav = pl.scan_parquet(f"{out}/groups/navigation/**/*.parquet", hive_partitioning=True).collect()
    assert nav["XS"].null_count() == nav.height - xs and nav.schema["XS_time"] == pl.Datetime("ns", "UTC")
    assert set(nav["station"].unique()) == {"BDA", "CYI"}

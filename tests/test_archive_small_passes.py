"""Wide tables of small passes (issue 17, per-pass overhead; docs/archive.md, Wide tables): a
group whose table of a pass ends under ``SMALL_PASS_ROWS`` rows goes to its station's
``@small_passes.parquet``, with a ``pass_id`` column in every wide table; a pass over it keeps a
file of its own. Every sample is in its group's table exactly once, at its own time, whatever the
pass sizes, the batching or the worker count."""

from __future__ import annotations

from pathlib import Path
from unittest import mock

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import lvdc.archive.parquet as parquet
from decode_fixtures import D, lvdc_stream, write_pass
from lvdc.archive.build import build_archive
from lvdc.archive.parquet import SMALL_PASS_ROWS, SMALL_PASSES_FILE, SmallPassesWriter, WideWriter
from test_archive_speed import _NAMES, _batch, _reference_rows

NAV = D["XS"].group  # one row a telemetry cycle: a pass of n cycles has n navigation rows


def _tiny_passes(root: Path, n: int) -> None:
    """``n`` passes of 12 s (two telemetry cycles) each, over three stations."""
    sent = lvdc_stream(0.0, 30.0 * n)
    for k in range(n):
        station = ("BDA", "CYI", "CRO")[k % 3]
        write_pass(root / f"{station.lower()}{k:03d}.lvdc", sent, station, 30.0 * k, 30.0 * k + 12.0)


def _parquet(archive: Path) -> list[Path]:
    return sorted(p for p in archive.rglob("*.parquet"))


def test_a_tiny_pass_writes_one_parquet_file_not_one_per_group(tmp_path):
    """Before: 9 files a tiny pass (its samples and 8 wide tables; bench/bench_archive.py --tiny,
    15.9 ms a pass). Now the pass's samples file, and per station one file a group."""
    n = 60
    (tmp_path / "rec").mkdir()
    _tiny_passes(tmp_path / "rec", n)
    m = build_archive([tmp_path / "rec"], tmp_path / "arch")
    files = _parquet(tmp_path / "arch")
    groups = {p.relative_to(tmp_path / "arch").parts[1] for p in files if p.parts[-5] == "groups"}
    assert len(m["passes"]) == n
    wide = [p for p in files if "groups" in p.parts]
    assert {p.name for p in wide} == {SMALL_PASSES_FILE}
    assert len(wide) == 3 * len(groups)  # one a group and station
    assert len(files) / n < 1.5, f"{len(files) / n:.1f} Parquet files a pass"
    assert m["files"] == sorted([str(p.relative_to(tmp_path / "arch")) for p in files] + ["_dictionary.json"])


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    """BDA: a small pass (0-200 s) and a large one (1,000 s on, more than SMALL_PASS_ROWS cycles);
    CYI: a small pass overlapping BDA's (150-300 s)."""
    root = tmp_path_factory.mktemp("mixed")
    cycle_s = 0.3 * 19.3  # 17 words a cycle, and an event pair every 7th (decode_fixtures)
    end_s = 1000.0 + (SMALL_PASS_ROWS + 200) * cycle_s
    sent = lvdc_stream(0.0, end_s)
    write_pass(root / "bda-a.lvdc", sent, "BDA", 0.0, 200.0)
    write_pass(root / "bda-b.lvdc", sent, "BDA", 1000.0, end_s)
    write_pass(root / "cyi.lvdc", sent, "CYI", 150.0, 300.0)
    out = tmp_path_factory.mktemp("mixed-arch") / "arch"
    return out, build_archive([root], out)


def _wide_values(archive: Path, group: str) -> pd.DataFrame:
    """Every value of the group's tables, read as a folder (pyarrow's dataset: a file it skipped,
    as it skips "_" names, would go missing here), with its pass id from the pass_id column."""
    t = pq.read_table(archive / "groups" / group)
    rows = []
    pid = t.column("pass_id").cast(pa.string()).to_numpy(zero_copy_only=False)
    for m in (m for m in D if m.group == group):
        ok = t.column(m.name).is_valid().to_numpy(zero_copy_only=False)
        assert np.array_equal(ok, t.column(f"{m.name}_time").is_valid().to_numpy(zero_copy_only=False))
        rows.append(pd.DataFrame({
            "name": m.name, "pass_id": pid[ok],
            "t_ns": t.column(f"{m.name}_time").cast(pa.int64()).to_numpy(zero_copy_only=False)[ok],
            "value": t.column(m.name).to_numpy(zero_copy_only=False)[ok]}))
    return pd.concat(rows, ignore_index=True)


def _samples_of(archive: Path, group: str) -> pd.DataFrame:
    s = pd.read_parquet(archive / "samples")
    s = s[(s.source == "realtime") & s.name.isin([m.name for m in D if m.group == group])]
    return pd.DataFrame({"name": s.name.astype(str), "pass_id": s.pass_id.astype(str),
                         "t_ns": s.time.astype("int64"), "value": s.value})


def test_a_small_and_a_large_pass_of_one_station_read_back_whole_and_once(mixed):
    out, m = mixed
    pids = {p["file"].split("/")[-1]: p["pass_id"] for p in m["passes"]}
    small, large, cyi = pids["bda-a.lvdc"], pids["bda-b.lvdc"], pids["cyi.lvdc"]
    bda = out / "groups" / NAV / "mission=SA-203" / "station=BDA"
    assert {p.name for p in bda.iterdir()} == {f"{large}.parquet", SMALL_PASSES_FILE}
    assert set(pq.read_table(bda / f"{large}.parquet").column("pass_id").cast(pa.string()).to_pylist()) == {large}
    assert set(pq.read_table(bda / SMALL_PASSES_FILE).column("pass_id").cast(pa.string()).to_pylist()) == {small}
    assert pq.read_table(bda / f"{large}.parquet").num_rows >= SMALL_PASS_ROWS
    key = ["name", "pass_id", "t_ns", "value"]
    want = _samples_of(out, NAV).sort_values(key).reset_index(drop=True)
    got = _wide_values(out, NAV).sort_values(key).reset_index(drop=True)
    assert set(want.pass_id) == {small, large, cyi}
    pd.testing.assert_frame_equal(want, got, check_dtype=False)  # every sample once, in its pass, at its time
    # the same through DuckDB's glob and the SQL view
    import duckdb

    n_glob = duckdb.sql(f"select count(XS) from read_parquet('{out}/groups/{NAV}/**/*.parquet', "
                        "hive_partitioning=true)").fetchall()[0][0]
    assert n_glob == (want.name == "XS").sum()
    from lvdc.views import sql

    with sql.connect(out) as db:
        rows = db.query(f"select pass_id, count(XS) as n from {NAV} group by pass_id").to_pylist()
    per_pass = {r["pass_id"]: r["n"] for r in rows}
    assert per_pass == want[want.name == "XS"].groupby("pass_id").size().to_dict()
    # the small file's rows: passes in acquisition order, each in row order
    t = pq.read_table(bda / SMALL_PASSES_FILE)
    assert t.column("row").to_pylist() == list(range(t.num_rows))


def test_the_archive_does_not_depend_on_the_worker_count(tmp_path):
    (tmp_path / "rec").mkdir()
    _tiny_passes(tmp_path / "rec", 24)
    trees = []
    for w in (1, 2):
        out = tmp_path / f"arch{w}"
        m = build_archive([tmp_path / "rec"], out, workers=w)
        trees.append(({str(p.relative_to(out)): p.read_bytes() for p in _parquet(out) if "groups" in p.parts},
                      m["files"]))
    assert trees[0] == trees[1]
    t = pq.read_table(next((tmp_path / "arch1" / "groups" / NAV).rglob(SMALL_PASSES_FILE)))
    pids = t.column("pass_id").cast(pa.string()).to_pylist()
    order = list(dict.fromkeys(pids))
    assert order == sorted(order)  # acquisition order: the stems number the passes in time order here
    starts = [pids.index(p) for p in order]
    assert all(t.column("row_time")[a].value <= t.column("row_time")[b].value for a, b in zip(starts, starts[1:]))


@settings(max_examples=60, deadline=None)
@given(sizes=st.lists(st.integers(0, 12), min_size=1, max_size=5), cut=st.integers(1, 40), data=st.data(),
       spill=st.sampled_from([0, 1 << 30]), row_group_rows=st.sampled_from([4, 1 << 17]))
def test_every_sample_once_whatever_the_pass_sizes_around_the_threshold(tmp_path_factory, sizes, cut, data, spill,
                                                                          row_group_rows):
    """Passes of 0-12 cycles against a threshold of 6 rows (patched: the rule, not the number),
    each fed in batches of ``cut`` samples: a group of a pass with 6 rows or more has a file of
    its own, the others are in the station's file, and the union is every pass's rows, once;
    the same when every pass spills its rows to a temporary file (``SPILL_BYTES`` 0) and when
    the station's file is written in row groups of 4 rows."""
    root = tmp_path_factory.mktemp("small")
    small = SmallPassesWriter(root, "SA-203", "BDA", D)
    ref, own = {}, {}
    with mock.patch.object(parquet, "SMALL_PASS_ROWS", 6), mock.patch.object(parquet, "SPILL_BYTES", spill), \
            mock.patch.object(SmallPassesWriter, "ROW_GROUP_ROWS", row_group_rows):
        for k, cycles in enumerate(sizes):
            pid = f"BDA-{k:02d}"
            # each cycle: BTC, then any of the other names, repeats included (a repeat starts a row)
            names = [n for _ in range(cycles)
                     for n in ["BTC"] + data.draw(st.lists(st.sampled_from(_NAMES[1:]), max_size=14))]
            info = type("I", (), {"station": "BDA", "index": k, "pass_id": pid})()
            w = WideWriter(root, "SA-203", info, D, hand_over_small=True)
            for a in range(0, len(names), cut):
                w.add(_batch(np.arange(a, min(a + cut, len(names))), names))
            own[pid] = {p.parent.parent.parent.name for p in w.close()}
            small.add(w.small)
            ref[pid] = _reference_rows(names)
        small_files = small.close()
    assert not [p for p in root.rglob("*") if p.name.startswith(".")]  # the spilled rows' files are gone
    for pid, groups in ref.items():
        assert own[pid] == {g for g, rows in groups.items() if len(rows) >= 6}
    assert {p.parent.parent.parent.name for p in small_files} == {
        g for groups in ref.values() for g, rows in groups.items() if len(rows) < 6}
    for g in {g for groups in ref.values() for g in groups}:
        t = pq.read_table(root / "groups" / g)
        pid_col = t.column("pass_id").cast(pa.string()).to_pylist()
        for pid, groups in ref.items():
            rows = groups.get(g, [])
            mine = [i for i, p in enumerate(pid_col) if p == pid]
            assert len(mine) == len(rows)
            sub = t.take(pa.array(mine, pa.int64())).sort_by("row")
            assert sub.column("row").to_pylist() == list(range(len(rows)))
            assert sub.column("cycle").to_pylist() == [r["cycle"] for r in rows]
            for m in (m for m in D if m.group == g):
                want = [r["cells"].get(m.name) for r in rows]
                assert sub.column(m.name).to_pylist() == [None if i is None else i + 0.5 for i in want]
                assert sub.column(f"{m.name}_time").cast(pa.int64()).to_pylist() == [
                    None if i is None else 1_000_000_000 + i * 10_000_000 for i in want]


def test_a_damaged_small_passes_file_is_named(mixed, tmp_path):
    """Corruption is reported as before: the SQL view names the file it cannot read."""
    import shutil

    from lvdc.errors import ArchiveError
    from lvdc.views import sql

    out, _ = mixed
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    bad = next((copy / "groups" / NAV).rglob(SMALL_PASSES_FILE))
    bad.write_bytes(b"PAR1" + bytes(range(256)))
    with pytest.raises(ArchiveError, match="small_passes"):
        sql.connect(copy)

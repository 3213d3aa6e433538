"""Archive speed (issue 17) without changing what is written: the wide tables' compiled row walk
against the rule it implements, however the samples are cut into batches."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from hypothesis import given, settings
from hypothesis import strategies as st

from decode_fixtures import D
from lvdc.archive.parquet import WideWriter
from lvdc.decoders.decode import SampleBatch

INFO = SimpleNamespace(station="BDA", index=0, pass_id="BDA-00")


def _reference_rows(names: list[str]) -> dict[str, list[dict]]:
    """The wide tables' row rule, one sample at a time (docs/archive.md, WideWriter): within a
    group, a new row starts where a quantity repeats or a telemetry cycle begins (at each BTC);
    each row maps a quantity to its sample's index."""
    cycle = 0
    out: dict[str, list[dict]] = {}
    cur: dict[str, int] = {}
    for k, n in enumerate(names):
        if n == "BTC":
            cycle += 1
        g = D[n].group
        rows = out.setdefault(g, [])
        if not rows or n in rows[-1]["cells"] or cur[g] != cycle:
            rows.append({"cycle": cycle, "cells": {}})
            cur[g] = cycle
        rows[-1]["cells"][n] = k
    return out


def _batch(idx: np.ndarray, names: list[str]) -> SampleBatch:
    ids = np.array([D[names[k]].id_code for k in idx], np.uint16)
    t = 1_000_000_000 + idx.astype(np.int64) * 10_000_000
    n = idx.size
    return SampleBatch(info=INFO, time_ns=t, t_grr_s=idx * 0.01, id_code=ids, data_bits=np.zeros(n, np.uint32),
                       value=idx.astype(np.float64) + 0.5, quality=np.zeros(n, np.uint8),
                       frame=np.zeros(n, np.int64), byte_offset=idx.astype(np.int64))


# a few groups' quantities and BTC, so that rows repeat, end at cycles and span batches
_NAMES = ["BTC", "XS", "YS", "ZS", "XDS"] + [m.name for m in D if m.group != D["XS"].group][:6]


@settings(max_examples=60, deadline=None)
@given(picks=st.lists(st.sampled_from(_NAMES), min_size=1, max_size=120),
       cuts=st.lists(st.integers(0, 120), max_size=6))
def test_wide_rows_follow_the_rule_in_any_batching(tmp_path_factory, picks, cuts):
    root = tmp_path_factory.mktemp("wide")
    ref = _reference_rows(picks)
    w = WideWriter(root, "SA-203", INFO, D)
    bounds = sorted({0, len(picks), *[c for c in cuts if c < len(picks)]})
    for a, b in zip(bounds[:-1], bounds[1:]):
        w.add(_batch(np.arange(a, b), picks))
    written = {p.parent.parent.parent.name: pq.read_table(p) for p in w.close()}
    assert set(written) == set(ref)
    for g, rows in ref.items():
        tab = written[g]
        assert tab.column("row").to_pylist() == list(range(len(rows)))
        assert tab.column("cycle").to_pylist() == [r["cycle"] for r in rows]
        first = [min(r["cells"].values()) for r in rows]
        assert tab.column("row_t_grr_s").to_pylist() == [k * 0.01 for k in first]
        for m in (m for m in D if m.group == g):
            want = [r["cells"].get(m.name) for r in rows]
            assert tab.column(m.name).to_pylist() == [None if k is None else k + 0.5 for k in want]
            assert tab.column(f"{m.name}_t_grr_s").to_pylist() == [None if k is None else k * 0.01 for k in want]
            times = tab.column(f"{m.name}_time").cast(pa.int64()).to_pylist()
            assert times == [None if k is None else 1_000_000_000 + k * 10_000_000 for k in want]


def test_wide_rows_carry_across_a_batch_that_holds_none_of_the_group(tmp_path):
    """A group's open row waits through a batch without its quantities and closes in the next."""
    names = ["BTC", "XS", "YS", "XS"]
    w = WideWriter(tmp_path, "SA-203", INFO, D)
    w.add(_batch(np.array([0, 1, 2]), names))
    w.add(_batch(np.array([], dtype=np.int64), names))
    w.add(_batch(np.array([3]), names))
    (nav,) = [pq.read_table(p) for p in w.close() if D["XS"].group in str(p)]
    assert nav.column("XS").to_pylist() == [1.5, 3.5]
    assert nav.column("YS").to_pylist() == [2.5, None]


def test_freed_memory_is_reused_inside_keep_freed_memory():
    """lvdc._heap: 100 MB of batch arrays freed and made again are served from the heap, not
    faulted in anew each time (issue 17: page faults were a fifth of a 50 M-word build's CPU). By
    default glibc gives a free heap top over 64 MB back to the kernel: the same rounds outside the
    block fault in about 0.4 of their pages again (development machine, glibc 2.35)."""
    import resource
    import sys

    import pytest

    from lvdc._heap import keep_freed_memory

    with keep_freed_memory() as took:
        if not took:
            pytest.skip(f"no glibc mallopt on {sys.platform}: nothing to prove")
        pages = 4 * (25 << 20) // resource.getpagesize()
        arrays = [np.ones(25 << 20, np.uint8) for _ in range(4)]  # the heap grows once
        del arrays
        f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        for _ in range(5):
            arrays = [np.ones(25 << 20, np.uint8) for _ in range(4)]
            del arrays
        faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0
    assert faults < 0.1 * pages


def test_keep_freed_memory_nests_and_threads_share_it():
    from concurrent.futures import ThreadPoolExecutor

    from lvdc import _heap

    def inner(_):
        with _heap.keep_freed_memory():
            return _heap._depth[0]

    with _heap.keep_freed_memory():
        with ThreadPoolExecutor(2) as pool:
            depths = list(pool.map(inner, range(4)))
        assert _heap._depth[0] in (0, 1)  # the block is counted with or without mallopt (NumPy is set too)
    assert _heap._depth[0] == 0
    assert all(d >= _heap._depth[0] for d in depths)


def test_files_under_sync_at_end_are_not_fsynced_one_by_one(tmp_path, monkeypatch):
    """lvdc._files: inside sync_at_end a committed file is left to the folder's one sync, also when
    named by a relative path; outside it, it is fsynced before its rename."""
    from lvdc import _files

    synced = []
    monkeypatch.setattr(_files, "_fsync", lambda p: synced.append(Path(p).name))
    monkeypatch.chdir(tmp_path)
    (tmp_path / "stage").mkdir()
    with _files.sync_at_end(tmp_path / "stage"):
        _files.atomic_write_text(Path("stage") / "a.txt", "a")
        tmp = _files.temporary_name(Path("stage") / "b.bin")
        tmp.write_bytes(b"b")
        _files.commit_file(tmp, Path("stage") / "b.bin")
        assert synced == []
        tmp = _files.temporary_name(tmp_path / "outside.bin")
        tmp.write_bytes(b"c")
        _files.commit_file(tmp, tmp_path / "outside.bin")
        assert synced == [tmp.name]  # a sibling of the staging folder is not under it
    assert (tmp_path / "stage" / "a.txt").read_text() == "a" and (tmp_path / "stage" / "b.bin").read_bytes() == b"b"


def _anon_huge_kb() -> int:
    import re
    from pathlib import Path

    text = Path("/proc/self/smaps_rollup").read_text()
    return int(re.search(r"AnonHugePages:\s*(\d+) kB", text).group(1))


def test_numpy_arrays_get_no_huge_pages_inside_keep_freed_memory():
    """lvdc._heap: inside the block NumPy does not madvise its large arrays into transparent huge
    pages. On this machine's kernel (THP "madvise") each first touch of such an array zeroed 2 MiB:
    36 % of a 2-worker archive build's samples were clear_page_erms under do_huge_pmd_anonymous_page
    (perf), system time 2.4-6 s of 7-11 s CPU on 20 M words, 0.6-1.0 s without (issue 17). Outside
    the block NumPy's own default holds (the user's NUMPY_MADVISE_HUGEPAGE is respected)."""
    import os
    from pathlib import Path

    import pytest

    from lvdc._heap import keep_freed_memory

    thp = Path("/sys/kernel/mm/transparent_hugepage/enabled")
    if not thp.exists() or "[madvise]" not in thp.read_text() or not Path("/proc/self/smaps_rollup").exists():
        pytest.skip("transparent huge pages are not in 'madvise' mode here: nothing to prove")
    if "NUMPY_MADVISE_HUGEPAGE" in os.environ:
        pytest.skip("the user chose NumPy's huge-page setting: lvdc keeps it")

    def huge_kb_of_a_fresh_array() -> int:
        before = _anon_huge_kb()
        a = np.ones(64 << 20, np.uint8)  # 64 MiB, above every mmap threshold: fresh pages
        grown = _anon_huge_kb() - before
        del a
        return grown

    with keep_freed_memory():
        inside = huge_kb_of_a_fresh_array()
    outside = huge_kb_of_a_fresh_array()
    if outside == 0:
        pytest.skip("the kernel gave NumPy's madvised array no huge pages: nothing to compare")
    assert inside == 0

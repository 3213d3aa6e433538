"""The MCAP export's compiled pieces and its file writer (issue 17), each against a reference: the
varint against the pure-Python encoder, the tail copy against a slice copy, the MessageIndex records against the ones the ``mcap`` package writes,
and the O_DIRECT writer's file against the bytes given (also when the file system refuses it)."""

from __future__ import annotations

import errno
import fcntl
import os
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from mcap.data_stream import RecordBuilder
from mcap.records import MessageIndex

from lvdc.archive import mcap_export as mx
from test_mcap import _archive, _pass

GRR_NS = 1_000_000_000_000_000_000
U64 = st.integers(0, 2**64 - 1)
# every length's first and last value: 2**(7k) - 1 is the largest of k bytes
EDGES = sorted({v for k in range(1, 10) for v in (2 ** (7 * k) - 1, 2 ** (7 * k))} | {0, 2**63, 2**64 - 1})


@settings(deadline=None)  # the first call loads the compiled kernel
@given(st.lists(st.one_of(U64, st.sampled_from(EDGES)), min_size=1, max_size=40))
@example(EDGES)
def test_property_varints_one_after_another_are_protobufs(values):
    a = np.full(11 * len(values) + 16, 0xAA, np.uint8)
    pa = np.uint64(0)
    for v in values:
        pa = mx._put_varint(a, pa, np.uint64(v))
    assert a[:int(pa)].tobytes() == b"".join(mx._pb_varint(v) for v in values)


@settings(deadline=None)
@given(st.lists(st.binary(min_size=0, max_size=70), min_size=1, max_size=12), st.data())
def test_property_tails_copied_one_after_another_are_the_slices(frags, data):
    pool = np.frombuffer(b"".join(frags), np.uint8)
    foff = np.zeros(len(frags) + 1, np.uint64)
    np.cumsum([len(f) for f in frags], out=foff[1:])
    picks = data.draw(st.lists(st.integers(0, len(frags) - 1), min_size=1, max_size=20))
    out = np.full(sum(len(frags[k]) for k in picks) + 16, 0x55, np.uint8)
    p = np.uint64(0)
    for k in picks:
        p = mx._copy(out, p, pool, foff[k], foff[k + 1])
    assert out[:int(p)].tobytes() == b"".join(frags[k] for k in picks)


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_property_message_indexes_are_the_mcap_packages_records(data):
    n_chan = data.draw(st.integers(2, 9))
    n = data.draw(st.integers(1, 80))
    chan = np.array(data.draw(st.lists(st.integers(1, n_chan - 1), min_size=n, max_size=n)), np.int64)
    log = np.sort(np.array(data.draw(st.lists(st.integers(0, 2**62), min_size=n, max_size=n)), np.int64))
    sizes = data.draw(st.lists(st.integers(40, 400), min_size=n, max_size=n))
    rec_off = np.concatenate([[0], np.cumsum(sizes)]).astype(np.uint64) + np.uint64(12345)
    a = data.draw(st.integers(0, n - 1))
    e = data.draw(st.integers(a + 1, n))
    got, chans, rel = mx._message_indexes(chan, log, rec_off, a, e, n_chan)
    rb, want_chans, want_rel = RecordBuilder(), [], []
    for c in range(n_chan):  # channel order; each channel's entries in record order
        rows = [(int(log[i]), int(rec_off[i] - rec_off[a])) for i in range(a, e) if chan[i] == c]
        if rows:
            want_chans.append(c)
            want_rel.append(rb.count)
            MessageIndex(channel_id=c, records=rows).write(rb)
    assert got.tobytes() == rb.end()
    assert chans.tolist() == want_chans and rel.tolist() == want_rel


def _direct_on(fd) -> bool:
    return bool(fcntl.fcntl(fd, fcntl.F_GETFL) & getattr(os, "O_DIRECT", 0))


def _write_pieces(path: Path, pieces, io) -> mx._DirectWriter:
    with open(path, "wb") as f:
        w = mx._DirectWriter(f, io)
        for p in pieces:
            w.write(p)
        w.close()
        assert not _direct_on(f.fileno())  # a plain file again for the fsync and close
    return w


@settings(max_examples=30, deadline=None)
@given(st.lists(st.integers(0, 40_000), min_size=0, max_size=12), st.booleans(), st.booleans())
def test_property_direct_writer_file_holds_exactly_the_bytes_given(sizes, threaded, as_array):
    rng = np.random.default_rng(len(sizes))
    pieces = [rng.integers(0, 256, k, dtype=np.uint8) for k in sizes]
    given_ = [p if as_array else p.tobytes() for p in pieces]
    with tempfile.TemporaryDirectory() as tmp, ThreadPoolExecutor(max_workers=1) as io:
        mp = pytest.MonkeyPatch()
        mp.setattr(mx, "DIRECT_BUFFER_BYTES", 3 * mx.DIRECT_ALIGN)  # many buffers, each switch exercised
        try:
            _write_pieces(Path(tmp) / "f", given_, io if threaded else None)
        finally:
            mp.undo()
        assert (Path(tmp) / "f").read_bytes() == b"".join(p.tobytes() for p in pieces)


@pytest.mark.parametrize("threaded", [False, True])
@pytest.mark.parametrize("refuse_at", [0, 2])
def test_direct_writer_falls_back_when_the_file_system_refuses_the_writes(tmp_path, monkeypatch, threaded, refuse_at):
    # a file system that takes the O_DIRECT flag but refuses its writes (EINVAL) from the k-th on:
    # what was refused, what was staged meanwhile and the rest are written through the file object
    real_write, calls = os.write, []

    def write(fd, data):
        if _direct_on(fd):
            calls.append(len(data))
            if len(calls) > refuse_at:
                raise OSError(errno.EINVAL, "Invalid argument")
        return real_write(fd, data)

    monkeypatch.setattr(mx, "DIRECT_BUFFER_BYTES", 2 * mx.DIRECT_ALIGN)
    monkeypatch.setattr(os, "write", write)
    pieces = [bytes([k]) * (1000 + 997 * k) for k in range(30)]
    with ThreadPoolExecutor(max_workers=1) as io:
        w = _write_pieces(tmp_path / "f", pieces, io if threaded else None)
    with open(tmp_path / "probe", "wb") as f:
        flag_taken = mx._DirectWriter(f).direct
    if flag_taken:  # else (no O_DIRECT here) every write was buffered from the start
        assert len(calls) == refuse_at + 1 and not w.direct
    assert (tmp_path / "f").read_bytes() == b"".join(pieces)


def test_export_bytes_do_not_depend_on_the_direct_writes(tmp_path, monkeypatch):
    t = GRR_NS + np.arange(3000, dtype=np.int64) * 40_000_000
    names = ["XS", "YS", "ZS", "CHIX", "TASEC"] * 600
    root = _archive(tmp_path / "a", [_pass("BDA", "p1", t, names)], grr_ns=GRR_NS)
    monkeypatch.setattr(mx, "DIRECT_BUFFER_BYTES", 4 * mx.DIRECT_ALIGN)
    mx.write_mcap(root, tmp_path / "direct.mcap")
    monkeypatch.setattr(mx._DirectWriter, "_set_direct", lambda self, on: False)
    mx.write_mcap(root, tmp_path / "buffered.mcap")
    a, b = (tmp_path / "direct.mcap").read_bytes(), (tmp_path / "buffered.mcap").read_bytes()
    assert len(a) > 8 * mx.DIRECT_ALIGN and a == b


TEXT = st.one_of(st.none(), st.text(max_size=12), st.sampled_from(["BDA", "pass00", "TBN", '"q"', "a\\b", "é", "\x01"]))


@settings(deadline=None)
@given(st.lists(TEXT, max_size=30), st.booleans())
def test_property_json_literals_of_a_column_are_json_dumps(values, sliced):
    # the Log messages' strings: the plain-text fast path and the escaping one give json.dumps's text
    import json

    import pyarrow as pa

    col = pa.array(["x"] + values + ["y"], pa.string())
    if sliced:  # a slice of a batch: the offsets do not start at 0
        col = col.slice(1, len(values))
    want = ["x"] + values + ["y"] if not sliced else values
    lits = [json.dumps("" if v is None else v) for v in want]
    assert mx._lit(col).to_pylist() == lits
    assert mx._inner(col).to_pylist() == [v[1:-1] for v in lits]

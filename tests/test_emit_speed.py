"""The emit pass and the archive's serial tail made cheaper (issue 17, branch archive3) without
changing a value: each new mechanism against the computation it replaced, on random input."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
from hypothesis import given, settings
from hypothesis import strategies as st

from lvdc._files import start_sync
from lvdc.archive.parquet import _octal9
from lvdc.decoders.station import WordBatch
from lvdc.telemetry.recording import FrameBatch


def _frames(rng: np.random.Generator, n: int, slots: int) -> FrameBatch:
    # frame times anywhere in int64's range that the shifts below cannot overflow (a hostile time tag)
    return FrameBatch(offset=np.sort(rng.integers(0, 2**40, n)), counter=rng.integers(0, 2**32, n),
                      time_ns=rng.integers(-(2**61), 2**61, n), crc_ok=np.ones(n, bool),
                      words=np.zeros((n, slots), np.uint64), status=np.zeros(n, np.uint8), timed=np.ones(n, bool))


def _reference(fb: FrameBatch, pos: np.ndarray, slots: int, period_ns: int, shift_ns: int):
    """The per-word gathers the emit pass made before (station.WordBatch, session 5): a row and a
    slot per word, the frame's value per word, then the sums."""
    row, slot = pos // slots, (pos % slots).astype(np.int16).astype(np.int64)
    t = fb.time_ns[row] + slot * period_ns
    return fb.counter[row], fb.offset[row] + 16 + 5 * slot, t - shift_ns


@settings(max_examples=200, deadline=None)
@given(n=st.integers(0, 40), slots=st.integers(1, 70), period_ns=st.integers(1, 10**8),
       shift_ns=st.integers(-(2**40), 2**40), keep=st.sampled_from(["all", "some"]),
       pick=st.sampled_from(["all", "some"]), seed=st.integers(0, 2**32 - 1))
def test_frame_columns_equal_the_per_word_gathers(n, slots, period_ns, shift_ns, keep, pick, seed):
    rng = np.random.default_rng(seed)
    fb = _frames(rng, n, slots)
    index = None if keep == "all" else np.flatnonzero(rng.random(n * slots) < 0.6)
    words = n * slots if index is None else index.size
    sel = None if pick == "all" else np.flatnonzero(rng.random(words) < 0.5)
    b = WordBatch(fb, index, np.zeros(words, np.uint64), np.zeros(words, np.uint16), np.zeros(words, np.uint32),
                  np.ones(words, bool), np.ones(words, bool), np.zeros(words), period_ns)
    pos = np.arange(n * slots) if index is None else index
    pos = pos if sel is None else pos[sel]
    got = b.frame_columns(sel, shift_ns)
    for g, want in zip(got, _reference(fb, pos, slots, period_ns, shift_ns)):
        assert g.dtype == np.int64
        np.testing.assert_array_equal(g, want)
    if sel is None:  # the properties are the same columns, unshifted
        for g, want in zip((b.frame, b.byte_offset, b.t_ns), _reference(fb, pos, slots, period_ns, 0)):
            np.testing.assert_array_equal(g, want)


def test_frame_columns_of_an_empty_batch():
    fb = _frames(np.random.default_rng(0), 0, 64)
    b = WordBatch(fb, None, *(np.zeros(0, t) for t in (np.uint64, np.uint16, np.uint32, bool, bool, float)), 1000)
    assert [c.size for c in b.frame_columns(None, 5)] == [0, 0, 0]


def _octal_reference(codes: np.ndarray) -> pa.Array:
    """What the events table's code_octal held before: numpy's per-element formatting, zfill to 9."""
    return pa.array(np.char.zfill(np.char.mod("%o", codes), 9), pa.string())


@settings(max_examples=200, deadline=None)
@given(st.lists(st.one_of(st.integers(-(2**26), 2**26), st.integers(-(8**9), 8**9),
                          st.sampled_from([0, 7, 8**8 - 1, 8**8, -(8**8), -(8**8) + 1, 8**9 - 1, -(8**9) + 1])),
                max_size=60))
def test_octal_codes_equal_numpys_formatting(codes):
    c = np.array(codes, np.int64)
    got = _octal9(c)
    assert got.type == pa.string()
    assert got.equals(_octal_reference(c) if c.size else pa.array([], pa.string()))


def test_octal_codes_past_nine_digits_and_the_documented_ones():
    # the data field's 26 bits and a time base's signed value, as tests/test_decode_archive.py shows them
    assert _octal9(np.array([4, 2**27 - 1, 0o1234, 7, -1, -(8**8)])).to_pylist() == [
        "000000004", "777777777", "000001234", "000000007", "-00000001", "-100000000"]
    big = np.array([8**9, -(2**63), 2**63 - 1, 5])
    assert _octal9(big).equals(_octal_reference(big))


def test_start_sync_flushes_on_a_thread_and_ends(tmp_path):
    (tmp_path / "f.bin").write_bytes(b"x" * 4096)
    t = start_sync(tmp_path)
    t.join(timeout=60)
    assert not t.is_alive()
    assert (tmp_path / "f.bin").read_bytes() == b"x" * 4096  # nothing written, nothing moved
    gone = start_sync(tmp_path / "missing")  # an error is the flush's own: ignored, the thread ends
    gone.join(timeout=60)
    assert not gone.is_alive()


def _full_pass(path, offset_ns: int, seed: int, frames: int = 300, slots: int = 16) -> None:
    """A recording whose every slot holds a word (no fill: the emit pass's broadcast path), TASEC
    carrying its own send time on a station clock ``offset_ns`` off."""
    from decode_fixtures import D, GRR_NS
    from lvdc.telemetry.recording import RecordingHeader, pack_frames
    from lvdc.telemetry.words import pack_telemetry_words

    rng = np.random.default_rng(seed)
    h = RecordingHeader(station="BDA", acquisition_ns=GRR_NS + offset_ns, dictionary_name=D.name,
                        dictionary_sha256=D.sha256, slots_per_frame=slots, metadata={"grr_utc_ns": GRR_NS})
    ids = np.resize(np.array([D[n].id_code for n in ("BTC", "TASEC", "XS", "YS", "ZS", "ETC")], np.uint16),
                    frames * slots)
    bits = rng.integers(0, 2**26, ids.size).astype(np.uint32)
    times = GRR_NS + offset_ns + np.arange(frames, dtype=np.int64) * h.frame_period_ns
    sent_s = (np.repeat(times, slots) + np.tile(np.arange(slots), frames) * h.word_period_ns - GRR_NS - offset_ns) / 1e9
    tasec = ids == D["TASEC"].id_code
    bits[tasec], _ = D["TASEC"].encode(sent_s[tasec])
    words = pack_telemetry_words(ids, bits).reshape(frames, slots)
    path.write_bytes(h.pack() + pack_frames(h, np.arange(frames), times, words))


@settings(max_examples=25, deadline=None)
@given(offset_ns=st.integers(-(10**9), 10**9), flips=st.lists(st.integers(0, 10**6), max_size=8),
       seed=st.integers(0, 2**16), full=st.booleans())
def test_emitted_times_offsets_and_frames_equal_the_formulas(tmp_path_factory, offset_ns, flips, seed, full):
    """Every emitted sample's time, mission time, byte offset and frame against the formulas
    (docs/dev/trust.md section 3), clean or with flipped bytes (the quarantine's path), in frames
    with fill slots or without (every slot a word)."""
    from decode_fixtures import lvdc_stream, write_pass
    from lvdc.decoders.decode import emit_pass, survey
    from lvdc.telemetry.recording import RecordingReader

    path = tmp_path_factory.mktemp("emit") / "p.lvdc"
    if full:
        _full_pass(path, offset_ns, seed)
    else:
        write_pass(path, lvdc_stream(0.0, 120.0, seed), "BDA", 0.0, 120.0, clock_offset_ns=offset_ns)
    raw = bytearray(path.read_bytes())
    for f in flips:  # damage after the header
        raw[200 + f % (len(raw) - 200)] ^= 0x5A
    path.write_bytes(bytes(raw))
    infos, d, grr_ns = survey([path], None, workers=1)
    info = infos[0]
    assert info.n_time_words and (offset_ns == 0 or info.clock_offset_ns != 0)
    with RecordingReader(path) as r:
        h = r.header
        batches = list(r)
    offsets = np.concatenate([fb.offset for fb in batches])
    counters = np.concatenate([fb.counter for fb in batches])
    times = np.concatenate([fb.time_ns for fb in batches])
    n = 0
    for b in emit_pass(info, d, grr_ns, {0: set()}, {0: set()}):
        row = np.searchsorted(offsets, b.byte_offset, "right") - 1  # the frame each word's bytes are in
        slot = (b.byte_offset - offsets[row] - 16) // 5
        assert ((b.byte_offset - offsets[row] - 16) % 5 == 0).all() and (slot < h.slots_per_frame).all()
        np.testing.assert_array_equal(b.frame, counters[row])
        want_ns = times[row] + slot * h.word_period_ns - info.clock_offset_ns
        np.testing.assert_array_equal(b.time_ns, want_ns)
        np.testing.assert_array_equal(b.receipt_ns, want_ns)
        np.testing.assert_array_equal(b.t_grr_s, (want_ns - grr_ns) / 1e9)
        n += len(b)
    assert n == info.words + info.duplicates_dropped


@settings(max_examples=60, deadline=None)
@given(n=st.sampled_from([0, 1, 2, 100, (1 << 16) - 1, 1 << 16, 70_000]), seed=st.integers(0, 2**32 - 1),
       inversions=st.integers(0, 3))
def test_samples_code_columns_and_order_equal_numpys(n, seed, inversions):
    """The samples writer's one-walk code columns and counts (lvdc.archive.parquet._dense_codes)
    against the gather and bincount they replace, either side of the compiled path's threshold;
    the order test against the comparison of neighbours."""
    from lvdc.archive.parquet import _dense_codes, _in_order, _sample_tables
    from lvdc.telemetry.dictionary import default_dictionary

    rng = np.random.default_rng(seed)
    _, dense, *_ = _sample_tables(default_dictionary())
    ids = rng.integers(0, 4096, n).astype(np.uint16)
    counts = rng.integers(0, 10, 4096)
    want_counts = counts + np.bincount(ids, minlength=4096)
    got = _dense_codes(ids, dense, counts)
    assert got.dtype == np.int32
    np.testing.assert_array_equal(got, dense[ids])
    np.testing.assert_array_equal(counts, want_counts)
    t = np.sort(rng.integers(-(2**62), 2**62, n))
    for _ in range(inversions if n > 1 else 0):
        k = int(rng.integers(1, n))
        t[k] = t[k - 1] - int(rng.integers(1, 10))
    assert _in_order(t) == bool(np.all(t[1:] >= t[:-1]))


def test_samples_code_past_twelve_bits_is_refused():
    import pytest

    from lvdc.archive.parquet import _dense_codes, _sample_tables
    from lvdc.telemetry.dictionary import default_dictionary

    _, dense, *_ = _sample_tables(default_dictionary())
    for n in (10, 1 << 17):  # the NumPy path and the compiled one
        ids = np.zeros(n, np.uint16)
        ids[n // 2] = 5000
        with pytest.raises(IndexError):
            _dense_codes(ids, dense, np.zeros(4096, np.int64))


def _finish_reference(pairer) -> dict:
    """The time-base rows as EventPairer.finish made them before (a station and a pass string per
    row through the sort): the same rows, values and dtypes are expected now."""
    from lvdc.telemetry.words import resolve_clock_s

    tb = pairer.tb
    t = np.concatenate([c[0] for c in tb])
    t_ns = np.concatenate([c[1] for c in tb])
    code = np.concatenate([c[2] for c in tb])
    val = np.concatenate([c[3] for c in tb])
    st = np.concatenate([np.full(c[0].size, c[4]) for c in tb])
    pid = np.concatenate([np.full(c[0].size, c[5]) for c in tb])
    o = np.argsort(t, kind="stable")
    t, t_ns, code, val, st, pid = t[o], t_ns[o], code[o], val[o], st[o], pid[o]
    isb = code == pairer.tbn
    bpos = np.flatnonzero(isb)
    bval = val[bpos]
    change = np.concatenate(([True], bval[1:] != bval[:-1])) if bpos.size else np.zeros(0, bool)
    epos = bpos[change]
    ipos = np.flatnonzero(~isb)
    k = np.searchsorted(ipos, epos) - 1
    tev = np.where(k >= 0, val[ipos[np.maximum(k, 0)]] if ipos.size else np.nan, np.nan)
    if pairer.t_i in pairer.clock:
        tev = resolve_clock_s(tev, t[epos])
    return {"time_ns": t_ns[epos], "t_grr_s": t[epos], "t_event_grr_s": tev, "code": val[epos].astype(np.int64),
            "station": st[epos], "pass_id": pid[epos]}


@settings(max_examples=60, deadline=None)
@given(parts=st.lists(st.tuples(st.integers(0, 40), st.sampled_from(["BDA", "CYI", "CROX"]),
                                st.sampled_from(["p1", "pass-02", "x"])), min_size=1, max_size=6),
       seed=st.integers(0, 2**32 - 1))
def test_time_base_events_equal_the_string_per_row_merge(parts, seed):
    from lvdc.decoders.events import EventPairer
    from lvdc.telemetry.dictionary import default_dictionary

    rng = np.random.default_rng(seed)
    p = EventPairer(default_dictionary())
    for n, station, pid in parts:  # TBN and T(I) words of one batch of a pass, times with ties
        code = np.where(rng.random(n) < 0.5, p.tbn, p.t_i).astype(np.int64)
        t = np.round(rng.uniform(0, 50, n), 1)
        p.tb.append((t, (t * 1e9).astype(np.int64), code, rng.integers(0, 4, n).astype(float), station, pid))
    want = _finish_reference(p)
    got = p.finish()[-1]
    for c, v in want.items():
        assert got[c].dtype == v.dtype, c
        np.testing.assert_array_equal(got[c], v)


@settings(max_examples=100, deadline=None)
@given(sizes=st.lists(st.integers(0, 5), max_size=12))
def test_largest_first_hands_out_large_items_first_and_keeps_the_order(sizes):
    from lvdc.decoders.decode import largest_first

    seen: list = []

    def mapper(fn, items, sizes_given, progress):  # a pool that takes the items in turn
        seen.extend(items)
        assert [sizes[k] for k in items] == sizes_given
        return [fn(it, progress=progress) for it in items]

    out = largest_first(mapper, lambda k, progress: (k, progress), list(range(len(sizes))), sizes, "p")
    assert out == [(k, "p") for k in range(len(sizes))]
    assert [sizes[k] for k in seen] == sorted(sizes, reverse=True)
    assert all(a < b for a, b in zip(seen, seen[1:]) if sizes[a] == sizes[b])  # ties in their order


@settings(max_examples=60, deadline=None)
@given(sizes=st.lists(st.sampled_from([0, 10, 1 << 30]), max_size=14), workers=st.integers(1, 3))
def test_the_local_engine_runs_small_items_in_turn_on_one_thread_and_keeps_the_order(sizes, workers):
    """Session 6, quiet machine: 1,000 tiny passes took 5.4 ms a pass on 2 threads (6.4 ms CPU) and
    3.6 ms on one: a tiny pass is mostly Python, and two threads only trade the GIL. The local
    engine runs the items under SMALL_ITEM_BYTES one after another in a single task, beside the
    large ones on the pool."""
    import threading

    from lvdc.decoders.decode import SMALL_ITEM_BYTES, thread_mapper

    assert SMALL_ITEM_BYTES < 1 << 30
    ran: dict = {}

    def fn(k, progress):
        ran[k] = threading.get_ident()
        return (k, progress)

    items = list(range(len(sizes)))
    assert thread_mapper(workers)(fn, items, sizes, "p") == [(k, "p") for k in items]
    small = [k for k in items if sizes[k] < SMALL_ITEM_BYTES]
    assert len({ran[k] for k in small}) <= 1  # in turn, on one thread
    assert sorted(ran) == items

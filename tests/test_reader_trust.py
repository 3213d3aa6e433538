"""Issue 12, "Archive trust": the reader and decoders keep their promises (docs/dev/trust.md 1-3,
docs/FORMAT.md section 5). Each test is the regression test of one finding (numbered as in the issue).
"""

from __future__ import annotations

import io
import json
import shutil
import struct
import zlib
from collections import Counter

import numpy as np
import pytest
from hypothesis import example, HealthCheck, given, settings
from hypothesis import strategies as st

from lvdc.decoders.decode import emit_pass, find_duplicates, survey
from lvdc.decoders.station import (
    QUARANTINE_REASONS,
    WORD_DUPLICATE_FRAME,
    WORD_SAMPLE,
    iter_words,
    summarize_recording,
    utc_iso,
)
from lvdc.errors import RecordingError
from lvdc.telemetry.dictionary import default_dictionary
from lvdc.telemetry.recording import (
    FRAME_CRC_FAILED,
    FRAME_DUPLICATE,
    FRAME_GOOD,
    MAGIC,
    RecordingHeader,
    RecordingReader,
    _IntervalSet,
    frame_size,
    pack_frames,
)
from lvdc.telemetry.words import FILL_WORD, pack_telemetry_words

D = default_dictionary()
SLOTS = 4
FB = frame_size(SLOTS)


def header(slots: int = SLOTS, **kw) -> RecordingHeader:
    base = dict(station="CYI", acquisition_ns=-110_192_807_000_000_000, dictionary_name=D.name,
                dictionary_sha256=D.sha256, slots_per_frame=slots, metadata={"test": True})
    base.update(kw)
    return RecordingHeader(**base)


def recording(n_frames: int = 12, seed: int = 0, slots: int = SLOTS):
    rng = np.random.default_rng(seed)
    words = pack_telemetry_words(rng.choice(D.codes, n_frames * slots),
                                 rng.integers(0, 2**26, n_frames * slots).astype(np.uint32)).reshape(n_frames, slots)
    h = header(slots)
    counter = np.arange(n_frames, dtype=np.uint32)
    times = h.acquisition_ns + counter.astype(np.int64) * h.frame_period_ns
    return h.pack() + pack_frames(h, counter, times, words), h, words


def read(data: bytes, chunk_bytes: int = 8 << 20, **kw):
    r = RecordingReader(io.BytesIO(data), chunk_bytes=chunk_bytes, **kw)
    return r, list(r)


def good_frames(batches) -> dict[int, np.ndarray]:
    return {c: w.copy() for b in batches for c, s, w in zip(b.counter.tolist(), b.status.tolist(), b.words)
            if s == FRAME_GOOD}


def raw_header(*, station: bytes = b"CYI ", name: bytes = D.name.encode(), digest: bytes | None = None,
               meta: bytes = b"{}", slots: int = SLOTS, period: int = 4_166_667, acq: int = 0) -> bytes:
    """A header built byte by byte (docs/FORMAT.md section 2) with a valid CRC, whatever its fields hold."""
    digest = bytes.fromhex(D.sha256) if digest is None else digest
    length = 32 + 1 + len(name) + 32 + 4 + len(meta) + 4
    body = (struct.pack(">8sHI4sqHI", MAGIC, 1, length, station, acq, slots, period) + bytes([len(name)]) + name
            + digest + struct.pack(">I", len(meta)) + meta)
    return body + struct.pack(">I", zlib.crc32(body))


# ---- finding 4: resynchronisation loses no good data -----------------------------------------


def test_bytes_deleted_inside_a_frame_cost_that_frame_only():
    data, h, words = recording(10)
    hb = len(h.pack())
    at = hb + 4 * FB + 30  # inside frame 4's slots
    d = data[:at] + data[at + 7:]
    r, batches = read(d)
    # the damaged frame is a short region from its sync to frame 5's: frame 5 is read, not swallowed
    assert [(i.kind, i.offset, i.frame, i.length) for i in r.issues] == [("crc", hb + 4 * FB, 4, FB - 7)]
    st_ = r.stats
    assert (st_.frames_good, st_.frames_bad, st_.frames_missing, st_.sync_losses) == (9, 1, 0, 1)
    assert st_.header_bytes + st_.bytes_in_frames + st_.bytes_unframed == st_.bytes_read == len(d)
    g = good_frames(batches)
    assert set(g) == set(range(10)) - {4}
    assert all(np.array_equal(g[c], words[c]) for c in g)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), frame=st.integers(1, 8), kind=st.sampled_from(["delete", "insert", "flip"]),
       pos=st.integers(0, FB - 1), n=st.integers(1, 2 * FB))
def test_damage_inside_one_frame_leaves_every_other_frame_decoded(seed, frame, kind, pos, n):
    data, h, words = recording(10, seed=seed % 997)
    hb = len(h.pack())
    at = hb + frame * FB + pos
    rng = np.random.default_rng(seed)
    if kind == "delete":
        n = min(n, FB - pos)  # inside this frame
        d = data[:at] + data[at + n:]
    elif kind == "insert":
        d = data[:at] + rng.integers(0, 256, n, dtype=np.uint8).tobytes() + data[at:]
    else:
        d = bytearray(data)
        d[at] ^= 1 << int(rng.integers(0, 8))
        d = bytes(d)
    r, batches = read(d)
    g = good_frames(batches)
    others = set(range(10)) - {frame}
    assert others <= set(g)
    assert all(np.array_equal(g[c], words[c]) for c in others)
    st_ = r.stats
    assert st_.header_bytes + st_.bytes_in_frames + st_.bytes_unframed == st_.bytes_read == len(d)


def _everything(data: bytes, chunk: int):
    r, batches = read(data, chunk_bytes=chunk)
    cols = ("offset", "counter", "time_ns", "crc_ok", "status", "timed")
    frames = {c: np.concatenate([getattr(b, c) for b in batches]).tolist() for c in cols}
    frames["words"] = np.concatenate([b.words for b in batches]).tolist()
    streamed = [i for b in batches for i in b.issues]
    assert streamed == r.issues  # the batches carry every issue row, in file order
    return frames, r.stats.as_dict(), r.issues


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), n_damage=st.integers(1, 6))
# found by hypothesis: the hunt's cut at a buffer's end fell on a sync already judged, and was taken
# for a frame start (a 27-byte "short frame" with 200-byte buffers, a 40-byte bad frame with one read)
@example(seed=38288, n_damage=4)
def test_results_do_not_depend_on_the_buffer_size(seed, n_damage):
    data, h, _ = recording(40, seed=seed % 997)
    hb = len(h.pack())
    rng = np.random.default_rng(seed)
    d = bytearray(data)
    for _ in range(n_damage):
        pos = int(rng.integers(hb, len(d)))
        what = int(rng.integers(0, 3))
        if what == 0:
            d[pos] ^= 1 << int(rng.integers(0, 8))
        elif what == 1:
            del d[pos:pos + int(rng.integers(1, 2 * FB))]
        else:
            junk = rng.integers(0, 256, int(rng.integers(1, 3 * FB)), dtype=np.uint8).tobytes()
            if rng.random() < 0.5:  # a sync marker inside the junk, to tempt the hunt
                junk = junk[:3] + b"\x1a\xcf\xfc\x1d" + junk[3:]
            d[pos:pos] = junk
    d = bytes(d)
    ref = _everything(d, 1 << 20)
    for chunk in (1, 4 * FB + 1, 5 * FB, 7 * FB + 3, 200, 1000):
        assert _everything(d, chunk) == ref, chunk


def test_byte_offsets_follow_the_header_length_field_not_a_repacked_header():
    meta = json.dumps({"mission": "SA-203", "pass": 3}).encode()  # ordinary spacing: ", " and ": "
    assert b", " in meta
    hdr = raw_header(meta=meta)
    data, h, words = recording(6)
    frames = data[len(h.pack()):]
    d = bytearray(hdr + frames)
    d[len(hdr) + 2 * FB + 20] ^= 0x10  # inside frame 2
    r, batches = read(bytes(d))
    assert r.header.metadata == {"mission": "SA-203", "pass": 3}
    assert r.stats.header_bytes == len(hdr) != len(r.header.pack())
    assert [(i.kind, i.offset, i.frame) for i in r.issues] == [("crc", len(hdr) + 2 * FB, 2)]
    assert batches[0].offset.tolist() == [len(hdr) + k * FB for k in range(6)]
    assert r.stats.header_bytes + r.stats.bytes_in_frames + r.stats.bytes_unframed == r.stats.bytes_read


# ---- finding 10: odd fields in a header with a valid CRC -----------------------------------------


@pytest.mark.parametrize("fields, message", [
    (dict(meta=b"[" * 100_000 + b"]" * 100_000), "nests too deeply"),
    (dict(meta=b"[1, 2]"), "is a JSON list; expected an object"),
    (dict(meta=b"3"), "is a JSON int; expected an object"),
    (dict(meta=b"null"), "is a JSON NoneType; expected an object"),
    (dict(meta=b"{\"a\": "), "is not UTF-8 JSON"),
    (dict(meta=b"\xff{}"), "is not UTF-8 JSON"),
    (dict(station=b"B/A "), "station code at byte 14"),
    (dict(station=b"..  "), "station code at byte 14"),
    (dict(station=b"\x01BD "), "station code at byte 14"),
    (dict(station=b"B A "), "station code at byte 14"),
    (dict(station=b"\xffBD "), "station code at byte 14"),
    (dict(station=b"    "), "station code at byte 14"),
    (dict(name=b""), "dictionary name at byte 33 is empty"),
    (dict(name=b"\xff" * 255), "dictionary name at byte 33 is not UTF-8"),
])
def test_odd_header_fields_are_one_clear_recording_error(fields, message):
    with pytest.raises(RecordingError, match=message) as ei:
        RecordingReader(io.BytesIO(raw_header(**fields)))
    assert "<stream>" in str(ei.value) or "BytesIO" in str(ei.value) or ei.value.args


def test_a_255_byte_dictionary_name_is_accepted(tmp_path):
    name = "D" * 255
    p = tmp_path / "long.lvdc"
    p.write_bytes(raw_header(name=name.encode()))
    r, batches = read(p.read_bytes())
    assert r.header.dictionary_name == name and not r.issues
    s = summarize_recording(p)
    assert s["dictionary"]["name"] == name and s["dictionary"]["match"] is False and s["status"] == "clean"


@pytest.mark.parametrize("grr", [10**30, -(10**30), 2**63, "1966-07-05", 1.5e18, True, None])
def test_odd_grr_utc_ns_in_metadata_is_an_issue_row_not_a_traceback(tmp_path, samples_dir, grr):
    src = (samples_dir / "sa203-bda-clean.lvdc").read_bytes()
    h = RecordingHeader.unpack_from(io.BytesIO(src))
    meta = dict(h.metadata, grr_utc_ns=grr)
    hdr = raw_header(station=b"BDA ", meta=json.dumps(meta).encode(), slots=h.slots_per_frame, acq=h.acquisition_ns)
    p = tmp_path / "BDA-odd.lvdc"
    p.write_bytes(hdr + src[len(h.pack()):])
    infos, d, grr_ns = survey([p], None, workers=1)
    assert -(2**63) <= grr_ns < 2**63 and grr_ns == infos[0].station_grr_ns
    rows = [(i.kind, i.detail) for i in infos[0].issues]
    if grr is None:
        assert rows == []
    else:
        assert len(rows) == 1 and rows[0][0] == "metadata" and "not used" in rows[0][1]
    assert summarize_recording(p)["metadata"]["grr_utc_ns"] == grr


def test_utc_iso_outside_the_calendar_is_a_plain_figure():
    assert utc_iso(0) == "1970-01-01T00:00:00.000000000Z"
    assert utc_iso(-110_192_812_000_000_001) == "1966-07-05T14:53:07.999999999Z"
    assert utc_iso(2**63 - 1) == "2262-04-11T23:47:16.854775807Z"
    assert utc_iso(10**30) == f"{10**30} ns"
    assert utc_iso(-(10**30)) == f"{-(10**30)} ns"


# ---- finding 5: nothing invented -----------------------------------------------------------------


def test_damaged_sample_every_word_is_a_sample_or_a_quarantine_row(samples_dir):
    path = samples_dir / "sa203-bda-damaged.lvdc"
    with RecordingReader(path) as r0:
        hb = r0.stats.header_bytes
    fb = frame_size(64)
    n_words = n_samples = n_dupframe = 0
    q_rows = []
    with RecordingReader(path, keep_issues=False) as r:
        for b in iter_words(r, D):
            assert not (b.word == FILL_WORD).any()
            n_words += len(b)
            n_samples += int(b.sample.sum())
            n_dupframe += int((b.word_class == WORD_DUPLICATE_FRAME).sum())
            assert D.known(b.id_code[b.sample]).all()  # no sample has an unknown id
            q = b.quarantine
            q_rows += list(zip(q.byte_offset.tolist(), q.frame.tolist(), q.slot.tolist(), q.receipt_ns.tolist(),
                               q.word.tolist(), q.reason.tolist(), map(bytes, q.raw)))
    assert n_words == n_samples + n_dupframe + len(q_rows)
    assert Counter(row[5] for row in q_rows) == {"crc_frame": 2, "untimed_frame": 48}
    # frame 5: one bit of byte 40 flipped, in slot 4 (bytes 36..40); its CRC fails, so none of its
    # words is a sample (trust.md section 1, rule 4); it is in step, so its rows are timed
    crc = [row for row in q_rows if row[5] == "crc_frame"]
    assert (hb + 5 * fb + 36, 5, 4) in [(o, f, s) for o, f, s, *_ in crc]
    assert all(f == 5 and t != -1 and raw == w.to_bytes(5, "big") for _, f, _, t, w, _, raw in crc)
    # frame 31 (the 31st frame in the file: 12 dropped, 20 twice) is out of step: 37 bytes inserted
    untimed = [row for row in q_rows if row[5] == "untimed_frame"]
    assert all(hb + 31 * fb <= o < hb + 32 * fb and f == 31 and t == -1 for o, f, _, t, *_ in untimed)


def test_info_and_decode_count_the_same_words(samples_dir, tmp_path):
    path = samples_dir / "sa203-bda-damaged.lvdc"
    info = summarize_recording(path)
    infos, d, grr_ns = survey([path], None, workers=1)
    drop, kept = find_duplicates(infos, d, grr_ns)
    kinds: Counter = Counter()
    q: Counter = Counter()
    n = 0
    for s in emit_pass(infos[0], d, grr_ns, drop, kept):
        assert D.known(s.id_code).all()
        n += len(s.winners())
        kinds.update(i.kind for i in s.issues)
        q.update(s.quarantine.reason.tolist())
    p = infos[0]
    assert n == p.words == info["words"]["samples"] == 388
    assert dict(q) == {k: v for k, v in info["quarantine"].items() if v} == {"crc_frame": 2, "untimed_frame": 48}
    assert p.quarantined_by_reason == info["quarantine"]
    assert dict(kinds) == {k: v for k, v in info["issues"].items() if v}
    assert p.stats["sync_losses"] == info["sync_losses"] == 1
    assert p.words_in_duplicate_frames == info["words"]["in_duplicate_frames"]
    assert p.words_read == p.words + p.quarantined + p.duplicates_dropped + p.words_in_duplicate_frames
    assert info["words"]["unknown_id"] == 0
    # no parity failure is charged: frame 5's flipped fill word is crc_frame, and nothing goes to
    # TASEC (or any other code) for the misaligned words of frame 31
    assert [(r["id_octal"], r["parity_failures"]) for r in info["words_by_id"] if r["parity_failures"]] == []


def test_unknown_ids_are_quarantined_and_info_counts_them(tmp_path):
    h = header()
    unknown = 0o6543
    assert not D.known(np.array([unknown]))[0]
    w = pack_telemetry_words(np.array([D.codes[0], unknown, D.codes[1], unknown]), np.arange(4, dtype=np.uint32))
    p = tmp_path / "CYI-u.lvdc"
    p.write_bytes(h.pack() + pack_frames(h, [0], [h.acquisition_ns], w.reshape(1, 4)))
    s = summarize_recording(p)
    assert s["words"]["unknown_id"] == 2 and s["quarantine"]["unknown_id"] == 2 and s["status"] == "anomalies"
    assert s["words"]["samples"] == 2
    with RecordingReader(p) as r:
        b = next(iter_words(r, D))
    assert b.quarantine.reason.tolist() == ["unknown_id", "unknown_id"]
    assert b.quarantine.slot.tolist() == [1, 3]
    assert b.word_class.tolist() == [WORD_SAMPLE, 2, WORD_SAMPLE, 2]


def test_a_crc_failed_frame_in_step_is_timed_from_the_good_frame_before_it():
    data, h, words = recording(6)
    hb = len(h.pack())
    d = bytearray(data)
    d[hb + 3 * FB + 8] ^= 0xFF  # frame 3's time tag: CRC fails, the tag is not trusted
    d[hb + 0 * FB + 25] ^= 0x01  # frame 0's slot: CRC fails with no good frame before it
    r, batches = read(bytes(d))
    b = batches[0]
    assert b.status.tolist() == [FRAME_CRC_FAILED, 0, 0, FRAME_CRC_FAILED, 0, 0]
    assert b.timed.tolist() == [False, True, True, True, True, True]
    assert b.time_ns[3] == h.acquisition_ns + 3 * h.frame_period_ns


# ---- finding 3: bounded cost of damaged input ------------------------------------------------------


def test_issues_stream_with_the_batches_and_are_not_kept_when_asked():
    data, h, _ = recording(200)
    hb = len(h.pack())
    d = bytearray(data)
    for k in range(0, 200, 3):
        d[hb + k * FB + 20] ^= 1
    r1, b1 = read(bytes(d), chunk_bytes=10 * FB)
    r2, b2 = read(bytes(d), chunk_bytes=10 * FB, keep_issues=False)
    assert r2.issues == [] and len(r1.issues) == 67
    assert [i for b in b2 for i in b.issues] == r1.issues
    assert r2.stats.issues["crc"] == 67 and r2.stats.as_dict() == r1.stats.as_dict()
    assert max(len(b.issues) for b in b2) <= 12  # per batch, never the whole file's


def _reference_accounting(seq):
    """The per-frame rules of docs/FORMAT.md section 5 (counters in file order, None = CRC failed)."""
    seen, last, missing, pending, good, dup, bad, kinds = set(), None, 0, 0, 0, 0, 0, []
    for c in seq:
        if c is None:
            bad += 1
            pending += 1
            kinds.append("crc")
        elif c in seen:
            dup += 1
            kinds.append("duplicate")
        else:
            seen.add(c)
            good += 1
            if last is None or c > last:
                first = 0 if last is None else last + 1
                gap = c - first
                if gap > min(gap, pending):
                    missing += gap - min(gap, pending)
                    kinds.append("missing")
                last = c
            else:
                missing = max(0, missing - 1)
                kinds.append("out_of_order")
            pending = 0
    return (good, dup, bad, missing, last), kinds


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seq=st.lists(st.one_of(st.none(), st.integers(0, 30)), min_size=1, max_size=60),
       chunk=st.sampled_from([1, 5 * FB, 1 << 20]))
def test_vectorized_accounting_matches_the_per_frame_rules(seq, chunk):
    h = header()
    counters = np.array([0 if c is None else c for c in seq], np.uint32)
    w = np.full((len(seq), SLOTS), FILL_WORD, np.uint64)
    data = bytearray(h.pack() + pack_frames(h, counters, np.zeros(len(seq), np.int64), w))
    hb = len(h.pack())
    for k, c in enumerate(seq):
        if c is None:
            data[hb + k * FB + 6] ^= 0x40  # the counter field: CRC fails
    r, _ = read(bytes(data), chunk_bytes=chunk)
    st_ = r.stats
    expect, kinds = _reference_accounting(seq)
    assert (st_.frames_good, st_.frames_duplicated, st_.frames_bad, st_.frames_missing, st_.last_counter) == expect
    assert [i.kind for i in r.issues] == kinds


def test_interval_set_merges_and_answers_in_batches():
    s = _IntervalSet()
    s.add(np.array([5, 3, 4, 10, 12, 11, 20]))
    assert s.lo.tolist() == [3, 10, 20] and s.hi.tolist() == [5, 12, 20]
    s.add_range(6, 9)
    assert s.lo.tolist() == [3, 20] and s.hi.tolist() == [12, 20]
    s.add_range(21, 25)
    assert s.lo.tolist() == [3, 20] and s.hi.tolist() == [12, 25]
    assert s.contains(np.array([2, 3, 12, 13, 19, 25, 26])).tolist() == [False, True, True, False, False, True, False]
    assert 20 in s and 0 not in s


def test_out_of_order_frames_are_read_per_batch():
    # 60 k frames, every pair swapped: one out_of_order row per pair, nothing left missing
    n = 60_000
    h = header(slots=1)
    counter = np.arange(n, dtype=np.uint32).reshape(-1, 2)[:, ::-1].ravel()
    w = np.full((n, 1), FILL_WORD, np.uint64)
    data = h.pack() + pack_frames(h, counter, np.zeros(n, np.int64), w)
    r, _ = read(data, keep_issues=False)
    st_ = r.stats
    assert (st_.frames_good, st_.frames_missing, st_.frames_duplicated) == (n, 0, 0)
    assert st_.issues["out_of_order"] == n // 2 and st_.issues["missing"] == n // 2  # each pair: the later frame first, the earlier one counted missing until it comes


# ---- finding 8: what emit_pass yields, and the pass id ----------------------------------------------


def test_pass_id_is_the_recordings_own_name(tmp_path, samples_dir):
    src = samples_dir / "sa203-bda-clean.lvdc"
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    names = ["ANT-01.lvdc", "bad name.lvdc", "a/same.lvdc", "b/same.lvdc"]
    for nm in names:
        shutil.copy(src, tmp_path / nm)
    infos, _, _ = survey([tmp_path / nm for nm in names], None, workers=1)
    by_file = {str(i.path.relative_to(tmp_path)): i for i in infos}
    assert by_file["ANT-01.lvdc"].pass_id == "ANT-01" and by_file["ANT-01.lvdc"].issues == []
    fallback = {k: i.pass_id for k, i in by_file.items() if k != "ANT-01.lvdc"}
    assert sorted(fallback.values()) == sorted(f"BDA-{i.index:02d}" for k, i in by_file.items() if k != "ANT-01.lvdc")
    assert [i.kind for i in by_file["bad name.lvdc"].issues] == ["unsafe_name"]
    assert "is not a safe name" in by_file["bad name.lvdc"].issues[0].detail
    assert "another input" in by_file["a/same.lvdc"].issues[0].detail


def test_emit_pass_flags_losing_copies_and_carries_quarantine_and_issues(tmp_path, samples_dir):
    a, b = tmp_path / "BDA-a.lvdc", tmp_path / "BDA-b.lvdc"
    shutil.copy(samples_dir / "sa203-bda-clean.lvdc", a)
    shutil.copy(samples_dir / "sa203-bda-damaged.lvdc", b)
    infos, d, grr_ns = survey([a, b], None, workers=1)
    drop, kept = find_duplicates(infos, d, grr_ns)
    for info in infos:
        batches = list(emit_pass(info, d, grr_ns, drop, kept))
        dup = np.concatenate([s.duplicate for s in batches])
        assert int(dup.sum()) == info.duplicates_dropped == len(drop[info.index])
        for s in batches:
            assert s.receipt_ns.dtype == np.int64 and np.array_equal(s.receipt_ns, s.time_ns)
            assert s.duplicate.dtype == bool and len(s.winners()) == int((~s.duplicate).sum())
        assert info.words == sum(len(s.winners()) for s in batches)
        assert info.words_read == info.words + info.quarantined + info.duplicates_dropped + info.words_in_duplicate_frames
    damaged = next(i for i in infos if i.path == b)
    assert damaged.pass_id == "BDA-b"
    # every copy the later, damaged pass received stays available: its samples are all yielded
    assert damaged.duplicates_dropped + damaged.words == 388

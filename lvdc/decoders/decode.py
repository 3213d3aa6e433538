"""Station recordings (one or many passes) to merged, time-corrected telemetry samples.

The pipeline, in three streaming passes over the recordings (each in bounded memory):

1. **Survey** every recording: header, time span of its good frames, and its LVDC time words
   (TASEC, time from guidance reference release). A station's clock offset is the median of
   ``ground time - TASEC`` over its TASEC words, against the GRR epoch (the recordings' metadata
   ``grr_utc_ns`` when present, otherwise the earliest-acquiring station's estimate).
2. **Overlaps**: where two passes overlap in mission time, the same LVDC word was received twice.
   A word of the later pass is the *same word* as one of the earlier pass when it has the same
   identification code and data bits and its mission time is within ``match_tolerance_s`` (default
   three word periods, 12.5 ms). The copy that wins is the trusted one (a good frame beats one
   recovered from a CRC-failed frame); between equals, the pass that acquired first. The loser is
   dropped and counted; the winner carries ``Q_ALSO_RECEIVED``.
3. **Emit** (:func:`emit_pass`): decode each recording again and hand its samples (winners only) to a sink batch by
   batch: the archive writer streams them to Parquet.

Words whose parity fails are quarantined: they are issue rows with their raw bytes, never samples.
Words from frames whose CRC failed but whose own parity checks are kept, flagged ``Q_CRC_FRAME``.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Iterator

import numpy as np

from lvdc.decoders._match import match_words
from lvdc.decoders.station import WordBatch, check_dictionary, iter_words
from lvdc.errors import RecordingError
from lvdc.telemetry.dictionary import Dictionary
from lvdc.telemetry.recording import (
    FRAME_CRC_FAILED,
    FRAME_DUPLICATE,
    FRAME_GOOD,
    Issue,
    RecordingReader,
)
from lvdc.telemetry.words import split_fields

__all__ = [
    "Q_CRC_FRAME",
    "Q_INVALID",
    "Q_UNKNOWN_ID",
    "Q_ALSO_RECEIVED",
    "Q_CLOCK_ASSUMED",
    "QUALITY_FLAGS",
    "PassInfo",
    "SampleBatch",
    "survey",
    "find_duplicates",
    "emit_pass",
    "expand_paths",
]

Q_CRC_FRAME = 1  # recovered from a frame whose CRC failed (the word's own parity checks)
Q_INVALID = 2  # the LVDA's validity bit is clear
Q_UNKNOWN_ID = 4  # identification code not in the dictionary (value NaN)
Q_ALSO_RECEIVED = 8  # another station received the same word; this copy was kept
Q_CLOCK_ASSUMED = 16  # the station sent no time word: its clock offset is assumed zero
QUALITY_FLAGS = {
    "crc_frame": Q_CRC_FRAME, "invalid": Q_INVALID, "unknown_id": Q_UNKNOWN_ID,
    "also_received": Q_ALSO_RECEIVED, "clock_assumed": Q_CLOCK_ASSUMED,
}


def expand_paths(inputs: Iterable[str | Path]) -> list[Path]:
    """Recording paths from files and directories (``*.lvdc`` inside a directory, sorted)."""
    out: list[Path] = []
    for item in inputs:
        p = Path(item)
        if p.is_dir():
            out.extend(sorted(q for q in p.rglob("*.lvdc") if q.is_file()))
        else:
            out.append(p)
    return out


@dataclass(slots=True)
class PassInfo:
    """What the survey learnt about one recording."""

    path: Path
    index: int
    station: str
    acquisition_ns: int
    dictionary_match: bool
    metadata: dict
    bytes: int = 0
    first_ns: int | None = None
    last_ns: int | None = None
    n_time_words: int = 0
    station_grr_ns: int | None = None  # the GRR epoch read on this station's clock
    clock_offset_ns: int = 0  # station clock minus reference clock
    clock_spread_ns: int = 0  # median absolute deviation of ground time - TASEC
    stats: dict = field(default_factory=dict)
    issues: list[Issue] = field(default_factory=list)
    words: int = 0
    parity_quarantined: int = 0
    words_read: int = 0  # non-fill words in frames (good, CRC-failed or duplicated)
    words_in_duplicate_frames: int = 0
    duplicates_dropped: int = 0
    duplicates_kept: int = 0

    @property
    def pass_id(self) -> str:
        return f"{self.station}-{self.index:02d}"


@dataclass(slots=True)
class SampleBatch:
    """Decoded samples of one word batch of one pass (winners only), as parallel arrays."""

    info: PassInfo
    time_ns: np.ndarray  # int64, ground time corrected to the reference clock, ns UTC
    t_grr_s: np.ndarray  # float64, mission time from guidance reference release
    id_code: np.ndarray  # uint16
    data_bits: np.ndarray  # uint32 (the raw 26-bit word)
    value: np.ndarray  # float64
    quality: np.ndarray  # uint8, Q_* flags
    frame: np.ndarray  # int64 frame counter
    byte_offset: np.ndarray  # int64

    def __len__(self) -> int:
        return int(self.id_code.size)


def _open(path: Path, dictionary: Dictionary | None) -> tuple[RecordingReader, Dictionary, bool]:
    reader = RecordingReader(path)
    try:
        d, match = check_dictionary(reader, dictionary)
    except RecordingError:
        reader.close()
        raise
    return reader, d, match


def survey(paths: list[Path], dictionary: Dictionary | None, *, progress: Callable[[int], None] | None = None,
           grr_ns: int | None = None, workers: int = 2) -> tuple[list[PassInfo], Dictionary, int]:
    """Pass 1: spans and clock offsets. Returns the passes (in acquisition order), the dictionary
    used and the reference GRR epoch (ns UTC). Recordings are surveyed ``workers`` at a time (the
    NumPy, numba and I/O work releases the GIL)."""
    def one(k: int, path: Path) -> tuple[PassInfo, Dictionary]:
        reader, d, match = _open(path, dictionary)
        h = reader.header
        info = PassInfo(path=path, index=k, station=h.station, acquisition_ns=h.acquisition_ns,
                        dictionary_match=match, metadata=dict(h.metadata))
        tasec = d["TASEC"].id_code if "TASEC" in d else None
        offsets: list[np.ndarray] = []
        period = reader.header.word_period_ns
        with reader:
            for fb in reader:  # frames only: spans, and the TASEC words of good frames
                good = fb.status == FRAME_GOOD
                if good.any():
                    t = fb.time_ns[good]
                    info.first_ns = int(t.min()) if info.first_ns is None else min(info.first_ns, int(t.min()))
                    last = int(t.max()) + reader.header.frame_period_ns
                    info.last_ns = last if info.last_ns is None else max(info.last_ns, last)
                    if tasec is not None:
                        w = fb.words[good]
                        row, slot = np.nonzero((w >> np.uint64(28)) == np.uint64(tasec))
                        if row.size:
                            _, bits, _, ok = split_fields(w[row, slot])
                            value = d[tasec].decode(bits[ok])
                            t_w = t[row[ok]] + slot[ok].astype(np.int64) * period
                            offsets.append(t_w - np.rint(value * 1e9).astype(np.int64))
                if progress:
                    progress(len(fb) * reader.header.frame_bytes)
            info.stats = reader.stats.as_dict()
            info.bytes = reader.stats.bytes_read
        if offsets:
            o = np.concatenate(offsets)
            info.n_time_words = int(o.size)
            info.station_grr_ns = int(np.median(o))
            info.clock_spread_ns = int(np.median(np.abs(o - info.station_grr_ns)))
        return info, d

    if workers > 1 and len(paths) > 1:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            results = list(pool.map(lambda kp: one(*kp), enumerate(paths)))
    else:
        results = [one(k, p) for k, p in enumerate(paths)]
    infos = [r[0] for r in results]
    used = results[0][1] if results else None
    for (info, d) in results:
        if d.sha256 != used.sha256:
            raise RecordingError(f"{info.path}: recorded with dictionary {d.name!r}, unlike the other recordings "
                                 f"({used.name!r}); decode them separately")
    infos.sort(key=lambda i: (i.acquisition_ns, i.station, str(i.path)))
    for k, info in enumerate(infos):
        info.index = k
    if grr_ns is None:
        meta = [i.metadata.get("grr_utc_ns") for i in infos if isinstance(i.metadata.get("grr_utc_ns"), int)]
        if meta:
            grr_ns = int(meta[0])
        else:
            est = [i.station_grr_ns for i in infos if i.station_grr_ns is not None]
            grr_ns = est[0] if est else (infos[0].acquisition_ns if infos else 0)
    for info in infos:
        info.clock_offset_ns = 0 if info.station_grr_ns is None else info.station_grr_ns - grr_ns
    assert used is not None or not paths
    return infos, used, grr_ns


def _window_words(info: PassInfo, d: Dictionary, grr_ns: int, lo_s: float, hi_s: float):
    """(t_grr_s, id, bits, trusted, byte_offset) of a pass's non-quarantined words in a mission-time window."""
    parts = []
    reader, _, _ = _open(info.path, d)
    with reader:
        for b in iter_words(reader, d):
            keep = b.parity_ok & (b.frame_status != FRAME_DUPLICATE)
            if not keep.any():
                continue
            t = (b.t_ns[keep] - info.clock_offset_ns - grr_ns) / 1e9
            sel = (t >= lo_s) & (t <= hi_s)
            if sel.any():
                trusted = (b.frame_status[keep] == FRAME_GOOD)[sel]
                parts.append((t[sel], b.id_code[keep][sel], b.data_bits[keep][sel], trusted,
                              b.byte_offset[keep][sel]))
    if not parts:
        return tuple(np.empty(0, dt) for dt in (np.float64, np.uint16, np.uint32, bool, np.int64))
    return tuple(np.concatenate(c) for c in zip(*parts))


def find_duplicates(infos: list[PassInfo], d: Dictionary, grr_ns: int, *, match_tolerance_s: float | None = None
                    ) -> tuple[dict[int, set[int]], dict[int, set[int]]]:
    """Pass 2: same words received by overlapping passes.

    Returns ``(drop, kept)``: per pass index, the byte offsets of words to drop (the losing copies)
    and of words kept that another station also received.
    """
    drop: dict[int, set[int]] = {i.index: set() for i in infos}
    kept: dict[int, set[int]] = {i.index: set() for i in infos}
    spans = {}
    for i in infos:
        if i.first_ns is None:
            continue
        spans[i.index] = ((i.first_ns - i.clock_offset_ns - grr_ns) / 1e9, (i.last_ns - i.clock_offset_ns - grr_ns) / 1e9)
    for a in infos:
        for b in infos:
            if b.index <= a.index or a.index not in spans or b.index not in spans:
                continue
            lo = max(spans[a.index][0], spans[b.index][0])
            hi = min(spans[a.index][1], spans[b.index][1])
            if lo > hi:
                continue
            tol = match_tolerance_s if match_tolerance_s is not None else 3 * 4_166_667e-9
            wa = _window_words(a, d, grr_ns, lo - tol, hi + tol)
            wb = _window_words(b, d, grr_ns, lo - tol, hi + tol)
            _match(wa, wb, tol, drop[a.index] , drop[b.index], kept[a.index], kept[b.index])
    for i in infos:
        i.duplicates_dropped = len(drop[i.index])
        i.duplicates_kept = len(kept[i.index] - drop[i.index])
    return drop, kept


def _match(wa, wb, tol, drop_a, drop_b, kept_a, kept_b) -> None:
    """Pair words of two passes with the same (id, bits) whose mission times agree within tol."""
    ta, ia, ba, ra, oa = wa
    tb, ib, bb, rb, ob = wb
    if not ta.size or not tb.size:
        return
    key_a = (ia.astype(np.int64) << 26) | ba.astype(np.int64)
    key_b = (ib.astype(np.int64) << 26) | bb.astype(np.int64)
    m, order_a = match_words(key_a, ta, key_b, tb, tol)
    j = np.flatnonzero(m >= 0)
    a_idx = order_a[m[j]]
    later_wins = rb[j] & ~ra[a_idx]  # only the later copy is trusted: it wins
    drop_a.update(oa[a_idx[later_wins]].tolist())
    kept_b.update(ob[j[later_wins]].tolist())
    drop_b.update(ob[j[~later_wins]].tolist())
    kept_a.update(oa[a_idx[~later_wins]].tolist())


def emit_pass(info: PassInfo, d: Dictionary, grr_ns: int, drop: dict[int, set[int]], kept: dict[int, set[int]],
              *, progress: Callable[[int], None] | None = None) -> Iterator[SampleBatch]:
    """Pass 3 for one pass: decode it again and yield its samples (losing duplicate copies removed)."""
    reader, _, _ = _open(info.path, d)
    drop_arr = np.array(sorted(drop[info.index]), np.int64)
    kept_arr = np.array(sorted(kept[info.index]), np.int64)
    with reader:
        for b in iter_words(reader, d):
            if progress:
                progress(len(b.frames) * reader.header.frame_bytes)
            yield from _samples_of(info, b, d, grr_ns, drop_arr, kept_arr)
        info.issues = list(reader.issues)
        info.stats = reader.stats.as_dict()


def _samples_of(info: PassInfo, b: WordBatch, d: Dictionary, grr_ns: int, drop: np.ndarray, kept: np.ndarray):
    if not drop.size and not kept.size and bool(b.parity_ok.all()) and not b.frames.status.any():
        # the clean case (every frame good, every word's parity good, no overlap): no selection needed
        n = len(b)
        info.words_read += n
        q = np.where(d.known(b.id_code), 0, Q_UNKNOWN_ID).astype(np.uint8)
        q |= np.where(b.valid, 0, Q_INVALID).astype(np.uint8)
        if info.station_grr_ns is None:
            q |= Q_CLOCK_ASSUMED
        corrected = b.t_ns - info.clock_offset_ns
        info.words += n
        yield SampleBatch(info=info, time_ns=corrected, t_grr_s=(corrected - grr_ns) / 1e9, id_code=b.id_code,
                          data_bits=b.data_bits, value=b.value, quality=q, frame=b.frame, byte_offset=b.byte_offset)
        return
    status = b.frame_status
    dup = status == FRAME_DUPLICATE
    info.words_in_duplicate_frames += int(dup.sum())
    info.words_read += len(b)
    info.parity_quarantined += int((~b.parity_ok & ~dup).sum())
    keep = b.parity_ok & ((status == FRAME_GOOD) | (status == FRAME_CRC_FAILED))
    offsets = b.byte_offset
    if drop.size:
        keep &= ~np.isin(offsets, drop)
    if not keep.any():
        return
    idx = np.flatnonzero(keep)
    q = np.zeros(idx.size, np.uint8)
    q[status[idx] == FRAME_CRC_FAILED] |= Q_CRC_FRAME
    q[~b.valid[idx]] |= Q_INVALID
    q[~d.known(b.id_code[idx])] |= Q_UNKNOWN_ID
    off = offsets[idx]
    if kept.size:
        q[np.isin(off, kept)] |= Q_ALSO_RECEIVED
    if info.station_grr_ns is None:
        q |= Q_CLOCK_ASSUMED
    st_t = b.t_ns[idx]
    corrected = st_t - info.clock_offset_ns
    info.words += int(idx.size)
    yield SampleBatch(
        info=info, time_ns=corrected, t_grr_s=(corrected - grr_ns) / 1e9,
        id_code=b.id_code[idx], data_bits=b.data_bits[idx], value=b.value[idx], quality=q,
        frame=b.frame[idx], byte_offset=off,
    )

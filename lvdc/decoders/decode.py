"""Station recordings (one or many passes) to merged, time-corrected telemetry samples: the steps.

The three streaming passes over the recordings (each in bounded memory) that
:class:`lvdc.decoders.pipeline.DecodeSession` conducts (with the names, events, dumps, coverage
and issue rows around them); a recording is a file or one held in memory (:class:`MemoryRecording`):

1. **Survey** every recording: header, time span of its good frames, and its LVDC time words
   (TASEC, time from guidance reference release). A station's clock offset is the median of
   ``ground time - TASEC`` over its TASEC words, against the GRR epoch (the recordings' metadata
   ``grr_utc_ns`` when present, otherwise the earliest-acquiring station's estimate). TASEC is
   sent modulo 32,768 s (docs/FORMAT.md section 4.2): its epoch is the one that puts the offset
   nearest the GRR epoch (without metadata, the earliest pass is taken to be in TASEC's first span).
2. **Overlaps**: where two passes overlap in mission time, the same LVDC word was received twice.
   A word of the later pass is the *same word* as one of the earlier pass when it has the same
   identification code and data bits and its mission time is within ``match_tolerance_s`` (default
   three word periods, 12.5 ms). The copy that wins is the trusted one (a good frame beats one
   recovered from a CRC-failed frame); between equals, the pass that acquired first. The loser is
   flagged ``duplicate`` and counted; the winner carries ``Q_ALSO_RECEIVED``.
3. **Emit** (:func:`emit_pass`): decode each recording again and hand its samples to a sink batch by
   batch (docs/dev/trust.md section 3): every station's received words, the losing copies flagged,
   with the batch's quarantined words and issue rows: the session hands them to its consumer (the
   archive's Parquet writers, or :func:`lvdc.decoders.pipeline.decode` in memory).

What a sample is is one rule, :func:`lvdc.decoders.station.classify_words` (docs/dev/trust.md
section 1): words whose parity fails, whose code is unknown, or whose frame is at no known time are
quarantined (columnar rows with their raw bits), never samples; so are the words of every frame whose
CRC failed (reason ``crc_frame``, with their receipt time where the frame is in step after a good one).
"""

from __future__ import annotations

import io
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Iterator

import numpy as np

from lvdc.decoders.station import (
    QUARANTINE_REASONS,
    WORD_DUPLICATE_FRAME,
    WORD_SAMPLE,
    Quarantine,
    WordBatch,
    check_dictionary,
    iter_words,
)
from lvdc.errors import RecordingError
from lvdc.telemetry.dictionary import Dictionary
from lvdc.telemetry.names import safe_name
from lvdc.telemetry.recording import (
    DEFAULT_WORD_PERIOD_NS,
    FRAME_GOOD,
    Issue,
    RecordingReader,
)
from lvdc.telemetry.words import CLOCK_EPOCH_S, split_fields

__all__ = [
    "Q_CRC_FRAME",
    "Q_INVALID",
    "Q_UNKNOWN_ID",
    "Q_ALSO_RECEIVED",
    "Q_CLOCK_ASSUMED",
    "QUALITY_FLAGS",
    "MATCH_TOLERANCE_WORDS",
    "PassInfo",
    "SampleBatch",
    "survey",
    "find_duplicates",
    "overlapping_pairs",
    "emit_pass",
    "expand_paths",
    "MemoryRecording",
    "Mapper",
    "thread_mapper",
    "largest_first",
    "Source",
    "source_name",
    "source_size",
    "open_source",
]

Q_CRC_FRAME = 1  # no longer set: words of a CRC-failed frame are quarantined (crc_frame, trust.md §1)
Q_INVALID = 2  # the LVDA's validity bit is clear
Q_UNKNOWN_ID = 4  # no longer set: a word whose code is not in the dictionary is quarantined (trust.md §1)
Q_ALSO_RECEIVED = 8  # another station received the same word; this copy was kept
Q_CLOCK_ASSUMED = 16  # the station sent no time word: its clock offset is assumed zero
QUALITY_FLAGS = {
    "crc_frame": Q_CRC_FRAME, "invalid": Q_INVALID, "unknown_id": Q_UNKNOWN_ID,
    "also_received": Q_ALSO_RECEIVED, "clock_assumed": Q_CLOCK_ASSUMED,
}
#: Two passes' copies of a word are the same word within this many word periods of mission time
#: (the default ``match_tolerance_s``: 3 x DEFAULT_WORD_PERIOD_NS, 12.5 ms): room for what is left of
#: a station clock offset after its estimate, well under the 0.3 s between the LVDC's words.
MATCH_TOLERANCE_WORDS = 3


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


@dataclass(frozen=True, slots=True)
class MemoryRecording:
    """A recording held in memory (``bytes`` given to :func:`lvdc.decode`, a yaLVDC log's words).

    ``name`` is what the issue rows and the manifest show as its file; its stem names the pass.
    """

    name: str
    data: bytes


#: What the decoders read: a recording file, or one in memory.
Source = Path | MemoryRecording


def source_name(src: Source) -> str:
    """The file a source is shown as."""
    return src.name if isinstance(src, MemoryRecording) else str(src)


def source_size(src: Source) -> int:
    """The source's size in bytes (the progress counts bytes)."""
    return len(src.data) if isinstance(src, MemoryRecording) else os.path.getsize(src)


def open_source(src: Source, *, keep_issues: bool = True) -> RecordingReader:
    """A reader over the source; :class:`RecordingError` if it cannot be read at all."""
    if isinstance(src, MemoryRecording):
        f = io.BytesIO(src.data)
        f.name = src.name
        return RecordingReader(f, keep_issues=keep_issues)
    return RecordingReader(src, keep_issues=keep_issues)


@dataclass(slots=True)
class PassInfo:
    """What the survey learnt about one recording, and the counts its emit pass made.

    The word counts reconcile: ``words_read = words + quarantined + duplicates_dropped +
    words_in_duplicate_frames`` (``words``: samples kept; ``duplicates_dropped``: samples yielded
    flagged ``duplicate``, the losing copies of words another pass also received).
    """

    path: Path  # the recording (a MemoryRecording's name as a path: its stem names the pass)
    index: int
    station: str
    acquisition_ns: int
    dictionary_match: bool
    metadata: dict
    pass_id: str = ""  # the recording's own name (docs/dev/trust.md section 3), set by survey
    file: str = ""  # the recording as issue rows and the manifest show it
    source: Source | None = None  # what to read (default: path)
    bytes: int = 0
    first_ns: int | None = None
    last_ns: int | None = None
    n_time_words: int = 0
    station_grr_ns: int | None = None  # the GRR epoch read on this station's clock
    clock_offset_ns: int = 0  # station clock minus reference clock
    clock_spread_ns: int = 0  # median absolute deviation of ground time - TASEC
    stats: dict = field(default_factory=dict)
    issues: list[Issue] = field(default_factory=list)  # the pass's own rows (naming, metadata); not the reader's
    words: int = 0
    quarantined: int = 0
    quarantined_by_reason: dict = field(default_factory=lambda: {r: 0 for r in QUARANTINE_REASONS})
    words_read: int = 0  # non-fill words in frames (good, CRC-failed or duplicated)
    words_in_duplicate_frames: int = 0
    duplicates_dropped: int = 0
    duplicates_kept: int = 0

    @property
    def parity_quarantined(self) -> int:
        return self.quarantined_by_reason["parity"]


@dataclass(slots=True)
class SampleBatch:
    """Decoded samples of one word batch of one pass, as parallel arrays (docs/dev/trust.md section 3).

    ``time_ns`` is the sample time (when the LVDC took the value), ``receipt_ns`` the ground
    receipt time, both corrected to the reference clock; for a real-time word they are equal.
    ``duplicate`` marks the losing copies of words another pass also received: they belong to the
    pass's received words only, never to ``samples/`` (:meth:`winners`). ``quarantine`` holds the
    batch's quarantined words (columns), ``issues`` the reader's issue rows raised while reading it.
    """

    info: PassInfo
    time_ns: np.ndarray  # int64, sample time corrected to the reference clock, ns UTC
    t_grr_s: np.ndarray  # float64, mission time from guidance reference release
    id_code: np.ndarray  # uint16
    data_bits: np.ndarray  # uint32 (the raw 26-bit word)
    value: np.ndarray  # float64
    quality: np.ndarray  # uint8, Q_* flags
    frame: np.ndarray  # int64 frame counter
    byte_offset: np.ndarray  # int64
    receipt_ns: np.ndarray | None = None  # int64, ground receipt corrected to the reference clock (default time_ns)
    duplicate: np.ndarray | None = None  # bool, the losing copy of a word another pass received (default False)
    quarantine: Quarantine | None = None  # default: none
    issues: list[Issue] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.receipt_ns is None:
            self.receipt_ns = self.time_ns
        if self.duplicate is None:
            self.duplicate = np.zeros(self.id_code.size, bool)
        if self.quarantine is None:
            self.quarantine = Quarantine.empty()

    def __len__(self) -> int:
        return int(self.id_code.size)

    def winners(self) -> "SampleBatch":
        """The rows that are samples of the archive (not flagged ``duplicate``); the same batch if all are."""
        return self if not self.duplicate.any() else self._rows(~self.duplicate)

    def losers(self) -> "SampleBatch":
        """The rows flagged ``duplicate``: this pass's copies of words another pass's copy stands for."""
        return self._rows(self.duplicate)

    def _rows(self, k: np.ndarray) -> "SampleBatch":
        return SampleBatch(info=self.info, time_ns=self.time_ns[k], t_grr_s=self.t_grr_s[k], id_code=self.id_code[k],
                           data_bits=self.data_bits[k], value=self.value[k], quality=self.quality[k],
                           frame=self.frame[k], byte_offset=self.byte_offset[k], receipt_ns=self.receipt_ns[k],
                           duplicate=self.duplicate[k], quarantine=self.quarantine, issues=self.issues)


def _open(src: Source, dictionary: Dictionary | None) -> tuple[RecordingReader, Dictionary, bool]:
    reader = open_source(src, keep_issues=False)
    try:
        d, match = check_dictionary(reader, dictionary)
    except RecordingError:
        reader.close()
        raise
    return reader, d, match


def _survey_one(item: tuple[int, Source], dictionary: Dictionary | None,
                progress: Callable[[int], None] | None = None) -> tuple[PassInfo, Dictionary]:
    """Survey one recording (a task of its own: top level, so that a cluster's worker can run it)."""
    k, src = item
    reader, d, match = _open(src, dictionary)
    h = reader.header
    path = Path(src.name) if isinstance(src, MemoryRecording) else src
    info = PassInfo(path=path, index=k, station=h.station, acquisition_ns=h.acquisition_ns,
                    dictionary_match=match, metadata=dict(h.metadata), file=source_name(src), source=src)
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
        o = _same_clock_epoch(np.concatenate(offsets))
        info.n_time_words = int(o.size)
        info.station_grr_ns = int(np.median(o))
        info.clock_spread_ns = int(np.median(np.abs(o - info.station_grr_ns)))
    return info, d


#: How the per-recording work runs: ``mapper(fn, items, sizes, progress)`` returns
#: ``[fn(item, progress=...) for item in items]`` in order, however it spreads them (threads, a
#: Dask cluster: lvdc.decoders.engine); ``sizes`` are the items' bytes, for a mapper that reports
#: progress per finished item rather than passing ``progress`` on.
Mapper = Callable[[Callable, list, list, Callable[[int], None] | None], list]


#: Items (recordings, passes) smaller than this many bytes are run one after another in one task of
#: the local engine, not spread over its threads: their work is mostly Python, so two threads only
#: trade the GIL (session 6, quiet development machine, 1,000 passes of 3.2 kB each: 5.4 ms a pass
#: on 2 threads, 6.4 ms of CPU, against 3.6 ms on one). 256 kB is ~50,000 words, where a pass's NumPy
#: work (GIL released) begins to outweigh its few milliseconds of Python.
SMALL_ITEM_BYTES = 256 << 10


def thread_mapper(workers: int) -> Mapper:
    """The local engine: ``workers`` threads (the NumPy, numba, Arrow and I/O work releases the GIL);
    the items under :data:`SMALL_ITEM_BYTES` together as one task, in their order, started first."""
    def mapper(fn, items, sizes, progress):
        small = [k for k, s in enumerate(sizes) if s < SMALL_ITEM_BYTES]
        # the small ones first: a long run of them then goes on beside the large ones, not after
        tasks = ([small] if small else []) + [[k] for k, s in enumerate(sizes) if s >= SMALL_ITEM_BYTES]
        if workers > 1 and len(tasks) > 1:
            out: list = [None] * len(items)

            def run(ks):
                for k in ks:
                    out[k] = fn(items[k], progress=progress)

            with ThreadPoolExecutor(max_workers=workers) as pool:
                for f in [pool.submit(run, ks) for ks in tasks]:
                    f.result()
            return out
        return [fn(it, progress=progress) for it in items]
    return mapper


def largest_first(mapper: Mapper, fn: Callable, items: list, sizes: list, progress) -> list:
    """``mapper(fn, items, sizes, progress)`` with the items handed out largest first, the results
    back in the items' order. A pool that takes the items in turn then ends with small ones, so the
    last pass to finish is a short one, not a long one started late while the other cores wait
    (the classic longest-first rule; issue 17: the second core idle at the end of the passes)."""
    order = sorted(range(len(items)), key=lambda k: -sizes[k])  # stable: equal sizes keep their order
    done = mapper(fn, [items[k] for k in order], [sizes[k] for k in order], progress)
    out: list = [None] * len(items)
    for k, r in zip(order, done):
        out[k] = r
    return out


def survey(paths: list[Source], dictionary: Dictionary | None, *, progress: Callable[[int], None] | None = None,
           grr_ns: int | None = None, workers: int = 2, mapper: Mapper | None = None
           ) -> tuple[list[PassInfo], Dictionary, int]:
    """Pass 1: spans and clock offsets. Returns the passes (in acquisition order), the dictionary
    used and the reference GRR epoch (ns UTC). Recordings are surveyed ``workers`` at a time (the
    NumPy, numba and I/O work releases the GIL), or by ``mapper`` (:data:`Mapper`)."""
    from functools import partial

    mapper = mapper or thread_mapper(workers)
    results = largest_first(mapper, partial(_survey_one, dictionary=dictionary), list(enumerate(paths)),
                            [source_size(p) for p in paths], progress)
    infos = [r[0] for r in results]
    used = results[0][1] if results else None
    for (info, d) in results:
        if d.sha256 != used.sha256:
            raise RecordingError(f"{info.file}: recorded with dictionary {d.name!r}, unlike the other recordings "
                                 f"({used.name!r}); decode them separately")
    infos.sort(key=lambda i: (i.acquisition_ns, i.station, str(i.path)))
    for k, info in enumerate(infos):
        info.index = k
    _name_passes(infos)
    if grr_ns is None:
        meta = []
        for i in infos:
            v = i.metadata.get("grr_utc_ns")
            if v is None:
                continue
            if _is_int64(v) and abs(v - i.acquisition_ns) <= MAX_GRR_TO_ACQUISITION_NS:
                meta.append(v)
            else:
                shown = repr(v) if len(repr(v)) <= 40 else repr(v)[:37] + "..."
                i.issues.append(Issue(0, -1, "metadata", f"metadata grr_utc_ns is {shown}: expected an integer "
                                      f"ns UTC within {MAX_GRR_TO_ACQUISITION_NS // 86_400_000_000_000} days of the "
                                      "recording's acquisition; not used"))
        if meta:
            grr_ns = int(meta[0])
        else:
            est = [i.station_grr_ns for i in infos if i.station_grr_ns is not None]
            grr_ns = est[0] if est else (infos[0].acquisition_ns if infos else 0)
    for info in infos:
        if info.station_grr_ns is not None:  # TASEC's epoch: the one that puts this clock nearest GRR
            info.station_grr_ns = int(_same_clock_epoch(np.array([info.station_grr_ns]), grr_ns)[0])
        if info.station_grr_ns is not None and abs(info.station_grr_ns - grr_ns) > MAX_CLOCK_OFFSET_NS:
            # time words that put this station's clock a day or more off the others' are damage
            # (or another mission's), not a clock error: not applied, and the samples say so
            info.issues.append(Issue(0, -1, "clock", f"time words put the station clock "
                                     f"{(info.station_grr_ns - grr_ns) / 1e9:.3g} s off the reference (at most "
                                     f"{MAX_CLOCK_OFFSET_NS / 1e9:.0f} s): offset not applied, assumed zero"))
            info.station_grr_ns = None
        info.clock_offset_ns = 0 if info.station_grr_ns is None else info.station_grr_ns - grr_ns
    assert used is not None or not paths
    return infos, used, grr_ns


_CLOCK_EPOCH_NS = int(CLOCK_EPOCH_S * 1e9)


def _same_clock_epoch(offsets_ns: np.ndarray, reference_ns: int | None = None) -> np.ndarray:
    """``ground time - TASEC`` offsets moved by whole TASEC spans (32,768 s: TASEC is sent modulo
    it, lvdc.telemetry.words.CLOCK_EPOCH_S) to the span nearest ``reference_ns`` (default: the
    first offset). Station clocks are off by far less than half a span, so every TASEC word of a
    pass gives the same offset once its epoch is put back, and against the GRR epoch, its own."""
    ref = int(offsets_ns[0]) if reference_ns is None else int(reference_ns)
    k = np.floor_divide(offsets_ns - ref + _CLOCK_EPOCH_NS // 2, _CLOCK_EPOCH_NS)
    return offsets_ns - k * _CLOCK_EPOCH_NS


# plausibility bounds for times read from input (a crafted header can hold any int64): a GRR epoch
# more than 30 days from a pass's acquisition, or a station clock a day off, is damage
MAX_GRR_TO_ACQUISITION_NS = 30 * 86_400 * 1_000_000_000
MAX_CLOCK_OFFSET_NS = 86_400 * 1_000_000_000


def _is_int64(v: object) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and -(2**63) <= v < 2**63


def _name_passes(infos: list[PassInfo]) -> None:
    """Each pass's id: its recording's file stem when that is a safe name and unique among the
    inputs, else ``STATION-NN`` from the acquisition order, with an issue row saying why
    (docs/dev/trust.md section 3)."""
    stems: dict[str, int] = {}
    for i in infos:
        key = Path(i.path).stem.casefold()  # two stems differing in case collide on some file systems
        stems[key] = stems.get(key, 0) + 1
    taken = {Path(i.path).stem.casefold() for i in infos if safe_name(Path(i.path).stem)}
    for i in infos:
        stem = Path(i.path).stem
        if safe_name(stem) and stems[stem.casefold()] == 1:
            i.pass_id = stem
            continue
        pid = base = f"{i.station}-{i.index:02d}"
        n = 1
        while pid.casefold() in taken:
            n += 1
            pid = f"{base}-{n}"
        taken.add(pid.casefold())
        why = ("is not a safe name (1-64 letters, digits, '_', '-' or '.')" if not safe_name(stem)
               else "is the stem of another input too")
        shown = repr(stem) if len(repr(stem)) <= 80 else repr(stem)[:77] + "..."
        i.issues.append(Issue(0, -1, "unsafe_name", f"file stem {shown} {why}: pass id {pid} used instead"))
        i.pass_id = pid


def overlapping_pairs(spans: dict[int, tuple[float, float]]) -> list[tuple[int, int]]:
    """The pairs ``(a, b)``, ``a < b``, of pass indices whose closed spans overlap, by a sweep.

    The spans sorted by start (O(P log P)); each is paired only with the passes still open when it
    starts (a heap of ends drops the closed ones), so the work is O(P log P + K) for K overlapping
    pairs, not the O(P^2) of testing every pair (issue 17: 10,000 passes took 19 s). Sorted.
    """
    import heapq

    order = sorted(spans, key=lambda k: (spans[k][0], k))
    open_ends: list[tuple[float, int]] = []  # (end, index) of the passes that may still overlap
    open_set: set[int] = set()
    pairs: list[tuple[int, int]] = []
    for k in order:
        lo, hi = spans[k]
        while open_ends and open_ends[0][0] < lo:  # ended before this one starts: overlaps nothing later
            open_set.discard(heapq.heappop(open_ends)[1])
        pairs.extend((min(a, k), max(a, k)) for a in open_set)
        heapq.heappush(open_ends, (hi, k))
        open_set.add(k)
    pairs.sort()
    return pairs


_EMPTY_WORDS = (np.float64, np.uint16, np.uint32, bool, np.int64)


def _window_words(info: PassInfo, d: Dictionary, grr_ns: int, windows: list[tuple[float, float]]):
    """(t_grr_s, id, bits, trusted, byte_offset) of a pass's non-quarantined words inside any of
    ``windows`` (closed, mission time), sorted by time (stable: file order among equal times), in one
    read of the recording."""
    lo = np.array([w[0] for w in windows])
    hi = np.array([w[1] for w in windows])
    o = np.argsort(lo, kind="stable")
    lo, hi = lo[o], np.maximum.accumulate(hi[o])  # a word is inside some window iff t <= reach of the windows
    parts = []
    reader, _, _ = _open(info.source or info.path, d)
    with reader:
        for b in iter_words(reader, d):
            keep = b.sample
            if not keep.any():
                continue
            t = (b.t_ns[keep] - info.clock_offset_ns - grr_ns) / 1e9
            k = np.searchsorted(lo, t, "right") - 1  # the last window starting at or before t
            sel = (k >= 0) & (t <= hi[np.maximum(k, 0)])
            if sel.any():
                trusted = (b.frame_status[keep] == FRAME_GOOD)[sel]
                parts.append((t[sel], b.id_code[keep][sel], b.data_bits[keep][sel], trusted,
                              b.byte_offset[keep][sel]))
    if not parts:
        return tuple(np.empty(0, dt) for dt in _EMPTY_WORDS)
    cols = [np.concatenate(c) for c in zip(*parts)]
    o = np.argsort(cols[0], kind="stable")
    return tuple(c[o] for c in cols)


def _in_window(w, lo: float, hi: float):
    """The rows of time-sorted window words with lo <= t <= hi (a slice, no copy)."""
    a, b = np.searchsorted(w[0], lo, "left"), np.searchsorted(w[0], hi, "right")
    return tuple(c[a:b] for c in w)


def find_duplicates(infos: list[PassInfo], d: Dictionary, grr_ns: int, *, match_tolerance_s: float | None = None
                    ) -> tuple[dict[int, set[int]], dict[int, set[int]]]:
    """Pass 2: same words received by overlapping passes.

    Returns ``(drop, kept)``: per pass index, the byte offsets of words to drop (the losing copies)
    and of words kept that another station also received.

    The overlapping pairs come from a sweep over the spans sorted by start
    (:func:`overlapping_pairs`, O(P log P)); each recording that overlaps another is read once, for
    the words inside the union of its overlap windows, and its words are freed when the last pass
    overlapping it has been matched (issue 17: passes scaled quadratically, every overlapping pair
    re-reading both recordings whole). Pairs are matched in the order of the pair loop this
    replaces, so the result is the same.
    """
    drop: dict[int, set[int]] = {i.index: set() for i in infos}
    kept: dict[int, set[int]] = {i.index: set() for i in infos}
    spans = {}
    for i in infos:
        if i.first_ns is None:
            continue
        spans[i.index] = ((i.first_ns - i.clock_offset_ns - grr_ns) / 1e9, (i.last_ns - i.clock_offset_ns - grr_ns) / 1e9)
    tol = (match_tolerance_s if match_tolerance_s is not None
           else MATCH_TOLERANCE_WORDS * DEFAULT_WORD_PERIOD_NS / 1e9)
    pairs = overlapping_pairs(spans)
    by_index = {i.index: i for i in infos}
    windows: dict[int, list[tuple[float, float]]] = {}
    last_use: dict[int, int] = {}
    for n, (a, b) in enumerate(pairs):
        lo, hi = max(spans[a][0], spans[b][0]) - tol, min(spans[a][1], spans[b][1]) + tol
        windows.setdefault(a, []).append((lo, hi))
        windows.setdefault(b, []).append((lo, hi))
        last_use[a] = last_use[b] = n
    words: dict[int, tuple] = {}
    for n, (a, b) in enumerate(pairs):
        for k in (a, b):
            if k not in words:
                words[k] = _window_words(by_index[k], d, grr_ns, windows[k])
        lo, hi = max(spans[a][0], spans[b][0]) - tol, min(spans[a][1], spans[b][1]) + tol
        _match(_in_window(words[a], lo, hi), _in_window(words[b], lo, hi), tol, drop[a], drop[b], kept[a], kept[b])
        for k in (a, b):
            if last_use[k] == n:
                del words[k]  # no later pair needs it: memory holds only the passes still open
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
    # imported here, not at module level: _match is a numba kernel, and importing numba (~160 ms)
    # would cost every command that imports this module (``lvdc info`` uses expand_paths; issue 17)
    from lvdc.decoders._match import match_words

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
    """Pass 3 for one pass: decode it again and yield its samples batch by batch.

    Every sample of the pass is yielded; the losing copies of words another pass also received
    are flagged ``duplicate`` (not dropped), so each station's received words stay available.
    Each batch carries its quarantined words and the reader's issue rows (docs/dev/trust.md
    section 3); a batch may hold no samples and only those. The pass's counters are reset and
    counted anew, and ``info.stats`` set when the pass ends.
    """
    reader, _, _ = _open(info.source or info.path, d)
    drop_arr = np.array(sorted(drop[info.index]), np.int64)
    kept_arr = np.array(sorted(kept[info.index]), np.int64)
    info.words = info.quarantined = info.words_read = info.words_in_duplicate_frames = info.duplicates_dropped = 0
    info.quarantined_by_reason = {r: 0 for r in QUARANTINE_REASONS}
    with reader:
        for b in iter_words(reader, d):
            if progress:
                progress(len(b.frames) * reader.header.frame_bytes)
            s = _samples_of(info, b, grr_ns, drop_arr, kept_arr)
            if len(s) or len(s.quarantine) or s.issues:
                yield s
        info.stats = reader.stats.as_dict()


def _samples_of(info: PassInfo, b: WordBatch, grr_ns: int, drop: np.ndarray, kept: np.ndarray) -> SampleBatch:
    info.words_read += len(b)
    if b.all_samples:
        # the clean case (every word of the batch a sample): no selection needed
        idx = None
        q = np.where(b.valid, np.uint8(0), np.uint8(Q_INVALID))
    else:
        cls = b.word_class
        idx = np.flatnonzero(cls == WORD_SAMPLE)
        info.words_in_duplicate_frames += int(np.count_nonzero(cls == WORD_DUPLICATE_FRAME))
        for r, n in b.quarantine.counts().items():
            info.quarantined_by_reason[r] += n
            info.quarantined += n
        q = np.where(b.valid[idx], np.uint8(0), np.uint8(Q_INVALID))

    def pick(a: np.ndarray) -> np.ndarray:
        return a if idx is None else a[idx]

    # frame, byte offset and the time on the reference clock, each written once (issue 17)
    frame, off, corrected = b.frame_columns(idx, info.clock_offset_ns)
    dup = np.isin(off, drop) if drop.size else np.zeros(off.size, bool)
    if kept.size:
        q[np.isin(off, kept)] |= Q_ALSO_RECEIVED
    if info.station_grr_ns is None:
        q |= Q_CLOCK_ASSUMED
    t_grr_s = np.subtract(corrected, grr_ns)
    t_grr_s = np.divide(t_grr_s, 1e9, out=t_grr_s.view(np.float64))  # in place: the int64 difference, then s
    n_dup = int(np.count_nonzero(dup))
    info.duplicates_dropped += n_dup
    info.words += off.size - n_dup
    qa = b.quarantine
    if len(qa) and info.clock_offset_ns:
        known = qa.receipt_ns != -1
        qa = Quarantine(qa.byte_offset, qa.frame, qa.slot, np.where(known, qa.receipt_ns - info.clock_offset_ns, -1),
                        qa.word, qa.reason)
    # a real-time word is sent as the LVDC takes it: its sample time is its receipt time (trust.md §3)
    return SampleBatch(
        info=info, time_ns=corrected, t_grr_s=t_grr_s, id_code=pick(b.id_code),
        data_bits=pick(b.data_bits), value=pick(b.value), quality=q, frame=frame, byte_offset=off,
        receipt_ns=corrected, duplicate=dup, quarantine=qa, issues=b.issues,
    )

"""Decoding end to end, one call: recordings (or a yaLVDC log) to what the archive writes.

:class:`DecodeSession` conducts the three passes of :mod:`lvdc.decoders.decode` over its sources
(recording files, recordings in memory, or a yaLVDC PIO log read into one, :meth:`from_pio`):

1. **survey** (spans, clock offsets, the GRR epoch) and the names every pass is written under
   (mission, station and pass id fit to be paths, DESIGN.md invariant 7; an unsafe one is an issue
   row and is replaced);
2. **overlaps** (the same word received by two passes: the losing copy flagged ``duplicate``);
3. **emit**, ``workers`` passes at a time (NumPy, numba, Arrow and zstd release the GIL): each
   pass's sample batches go to the consumer's sink (:class:`PassSink`: the archive's Parquet
   writers, or the in-memory columns of :func:`decode`), while the session pairs the event words
   (:class:`lvdc.decoders.events.EventPairer`) and collects the compression dump words;

then it reassembles the dumps (:func:`lvdc.decoders.dumps.reassemble_dumps`, each reconstructed
sample at its tick time with its block's receipt time), merges the passes' coverage into spans and
gaps, and gathers every issue row, one :class:`lvdc.telemetry.recording.Issue` type for every source
(the reader's, the passes' own, dictionary and clock, unsafe names, the yaLVDC log's lines, the
dumps', unreadable inputs), in the order the archive's ``issues`` table holds them. The result is a
:class:`Decoding`; ``lvdc.archive.build`` writes it, :func:`decode` keeps it in memory.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Callable, Iterable, Protocol

import numpy as np

from lvdc.decoders.decode import (
    Mapper,
    MemoryRecording,
    PassInfo,
    SampleBatch,
    Source,
    emit_pass,
    expand_paths,
    find_duplicates,
    largest_first,
    open_source,
    source_name,
    source_size,
    survey,
    thread_mapper,
)
from lvdc.decoders.dumps import DumpResult, reassemble_dumps
from lvdc.decoders.events import EventPairer
from lvdc.decoders.yalvdc import load_definitions, read_pio_log
from lvdc.errors import LvdcError, RecordingError
from lvdc.telemetry.dictionary import Dictionary
from lvdc.telemetry.names import check_name, safe_name
from lvdc.telemetry.recording import Issue

__all__ = ["PassSink", "PassTarget", "DumpPass", "DumpSamples", "Decoding", "DecodeSession", "recording_sources",
           "SAMPLE_COLUMNS", "QUARANTINE_COLUMNS", "Decoded", "decode"]


class PassSink(Protocol):
    """Where one pass's batches go (the consumer's): ``write(batch, samples)`` for every batch of
    the pass (``batch`` every received word, the losing copies flagged ``duplicate``, with its
    quarantined words and issue rows; ``samples`` = ``batch.winners()``, possibly empty), and
    ``close()`` when the pass ends; what it returns is kept in :attr:`Decoding.sink_results`."""

    def write(self, batch: SampleBatch, samples: SampleBatch) -> None: ...

    def close(self) -> object: ...


@dataclass(frozen=True, slots=True)
class PassTarget:
    """What a pass's sink is made for: the pass, the names it is written under (safe names), and
    the mission, dictionary and GRR epoch of the decode."""

    info: PassInfo
    station: str
    pass_id: str
    mission: str
    dictionary: Dictionary
    grr_ns: int


@dataclass(frozen=True, slots=True)
class DumpPass:
    """The stand-in pass of one station's reconstructed dump samples (``<station>-dump``)."""

    station: str
    pass_id: str
    index: int = 0


@dataclass(slots=True)
class DumpSamples:
    """One station's samples reconstructed from the compression dumps (source ``compressed``): the
    batch's ``time_ns`` is each sample's tick time, its ``receipt_ns`` the receipt of its block's
    last word where ``receipt_known`` (docs/dev/trust.md section 3), else 0."""

    station: str
    batch: SampleBatch
    receipt_known: np.ndarray  # bool


@dataclass(slots=True)
class Decoding:
    """What a :class:`DecodeSession` decoded: every output of the archive but the files.

    ``station_of`` and ``pass_id_of`` give each pass's names as written (safe names), by
    ``PassInfo.index``; ``pass_issue_counts`` the issue rows each pass raised itself (the reader's
    and its own); ``events`` the event rows as chunks of parallel arrays
    (:meth:`lvdc.decoders.events.EventPairer.finish`); ``compressed_counts`` the reconstructed
    samples per quantity; ``coverage`` and ``gaps`` the merged passes' spans in mission time.
    """

    passes: list[PassInfo]
    dictionary: Dictionary
    grr_ns: int
    mission: str
    station_of: dict[int, str]
    pass_id_of: dict[int, str]
    sink_results: dict[int, object]
    pass_issue_counts: dict[int, int]
    events: list[dict]
    dumps: DumpResult
    dump_samples: list[DumpSamples]
    compressed_counts: dict[str, int]
    issues: list[Issue]
    unreadable: list[dict]
    coverage: list[dict]
    gaps: list[dict]
    time_reference: str = "utc"
    source_note: dict | None = None


def recording_sources(inputs: Iterable) -> list[Source]:
    """The sources of ``inputs``: files and folders (``*.lvdc`` inside, sorted), recordings in
    memory (``bytes``, named ``memory-NN.lvdc`` in input order) and :class:`MemoryRecording`.
    :class:`RecordingError` if there is none."""
    out: list[Source] = []
    n_mem = 0
    for item in inputs:
        if isinstance(item, (bytes, bytearray, memoryview)):
            out.append(MemoryRecording(f"memory-{n_mem:02d}.lvdc", bytes(item)))
            n_mem += 1
        elif isinstance(item, MemoryRecording):
            out.append(item)
        else:
            out.extend(expand_paths([item]))
    if not out:
        raise RecordingError("no recordings given (expected .lvdc files or directories holding them)")
    return out


def _shown(v) -> str:
    r = repr(v)
    return r if len(r) <= 80 else r[:77] + "..."


def _safe_names(infos: list[PassInfo], mission: str | None) -> tuple[str, dict, dict, list[Issue]]:
    """Mission, station and pass id of every pass as names fit to be paths (DESIGN.md, invariant 7).

    A name read from a recording that is not safe is an issue row (kind ``unsafe_name``, naming
    the field) and is replaced by one lvdc makes: mission ``unknown``, station ``unsafe-NN``, pass
    id ``<station>-NN`` (NN the acquisition order)."""
    rows: list[Issue] = []
    if mission is None:
        for i in infos:
            m = i.metadata.get("mission")
            if m is None:
                continue
            if safe_name(str(m)) is None or not isinstance(m, str):
                rows.append(Issue(0, -1, "unsafe_name", f"field mission: the recording's metadata names {_shown(m)}, "
                                  "not a safe name; the archive uses another", file=i.file))
            elif mission is None:
                mission = m
        mission = mission or "unknown"
    station_of, pid_of, used = {}, {}, set()
    for i in infos:
        st = safe_name(i.station)
        if st is None:
            st = f"unsafe-{i.index:02d}"
            rows.append(Issue(0, -1, "unsafe_name", f"field station: the recording names station "
                              f"{_shown(i.station)}, not a safe name; written as {st}", file=i.file, station=st))
        pid = safe_name(i.pass_id)
        if pid is None or pid == "compressed" or pid in used:
            fallback = f"{st}-{i.index:02d}"
            while fallback in used:
                fallback += "x"
            why = "not a safe name" if pid is None else "reserved or not unique"
            rows.append(Issue(0, -1, "unsafe_name", f"field pass_id: {_shown(i.pass_id)} is {why}; written as "
                              f"{fallback}", file=i.file, station=st, pass_id=fallback))
            pid = fallback
        used.add(pid)
        station_of[i.index], pid_of[i.index] = st, pid
    return mission, station_of, pid_of, rows


def _coverage(infos: list[PassInfo], grr_ns: int, pid_of: dict) -> tuple[list[dict], list[dict]]:
    """The passes' spans in mission time merged where they overlap, and the gaps between them."""
    spans = sorted(((i.first_ns - i.clock_offset_ns - grr_ns) / 1e9, (i.last_ns - i.clock_offset_ns - grr_ns) / 1e9,
                    pid_of[i.index]) for i in infos if i.first_ns is not None)
    merged: list[list] = []
    for lo, hi, pid in spans:
        if merged and lo <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], hi)
            merged[-1][2].append(pid)
        else:
            merged.append([lo, hi, [pid]])
    cover = [{"from_t_grr_s": lo, "to_t_grr_s": hi, "passes": p} for lo, hi, p in merged]
    gaps = [{"from_t_grr_s": a["to_t_grr_s"], "to_t_grr_s": b["from_t_grr_s"],
             "duration_s": b["from_t_grr_s"] - a["to_t_grr_s"]} for a, b in zip(cover, cover[1:])]
    return cover, gaps


def _dump_samples(dump_words: list[tuple], d: Dictionary, grr_ns: int) -> tuple[DumpResult, list[DumpSamples],
                                                                                 dict[str, int]]:
    """Reassemble the compression dumps from the winning CMPH/CMPD words, per station.

    A reconstructed sample's time is its tick time; its receipt time is the receipt of its block's
    last word when the dump decoder says (``DumpResult.receipt_t_grr_s``), else unknown."""
    if dump_words:
        t = np.concatenate([w[0] for w in dump_words])
        ids = np.concatenate([w[1] for w in dump_words])
        bits = np.concatenate([w[2] for w in dump_words])
        st = np.concatenate([np.full(w[0].size, w[3], dtype=object) for w in dump_words])
        names = np.where(ids == d["CMPH"].id_code, "CMPH", "CMPD")
    else:
        t, bits, st, names = np.empty(0), np.empty(0, np.uint32), np.empty(0, object), np.empty(0, str)
    r = reassemble_dumps(t, names, bits, st, d)
    out = []
    for station in sorted(set(r.station.tolist())):
        sel = r.station == station
        info = DumpPass(station=station, pass_id=f"{station}-dump")
        t_ns = grr_ns + np.rint(r.t_grr_s[sel] * 1e9).astype(np.int64)
        n = int(sel.sum())
        rx_s = r.receipt_t_grr_s[sel]
        known = np.isfinite(rx_s)
        rx_ns = grr_ns + np.rint(np.where(known, rx_s, 0.0) * 1e9).astype(np.int64)
        out.append(DumpSamples(station, SampleBatch(
            info=info, time_ns=t_ns, t_grr_s=r.t_grr_s[sel], id_code=r.id_code[sel], data_bits=r.raw[sel],
            value=r.value[sel], quality=np.zeros(n, np.uint8), frame=np.full(n, -1, np.int64),
            byte_offset=np.full(n, -1, np.int64), receipt_ns=rx_ns), known))
    counts: dict[str, int] = {}
    for b in r.blocks:
        counts[b["name"]] = counts.get(b["name"], 0) + b["n_samples"]
    return r, out, counts


@dataclass(frozen=True, slots=True)
class _PassTask:
    """One pass's emit work: the pass, its overlap sets, and its names."""

    info: PassInfo
    drop: dict
    kept: dict
    station: str
    pass_id: str


def _emit_one(task: _PassTask, *, d: Dictionary, grr_ns: int, mission: str, dump_codes: np.ndarray,
              sink_for: Callable[[PassTarget], PassSink] | None, progress: Callable[[int], None] | None = None):
    """Pass 3 of one pass into its sink (a task of its own: top level, so that a cluster's worker can
    run it): ``(info, sink result, events, dump words, issue rows)``."""
    info, st, pid = task.info, task.station, task.pass_id
    sink = sink_for(PassTarget(info, st, pid, mission, d, grr_ns)) if sink_for is not None else None
    events = EventPairer(d)
    dump_words, batch_issues = [], []
    is_dump = np.zeros(4096, bool)  # a lookup by 12-bit code: np.isin sorted every batch (issue 17)
    is_dump[dump_codes] = True
    for batch in emit_pass(info, d, grr_ns, task.drop, task.kept, progress=progress):
        batch_issues.extend(batch.issues)
        s = batch.winners()  # samples/ and everything derived keep one copy
        if sink is not None:
            sink.write(batch, s)
        if not len(s):
            continue
        events.add(s, pid, st)
        sel = np.flatnonzero(is_dump[s.id_code])
        if sel.size:
            dump_words.append((s.t_grr_s[sel], s.id_code[sel], s.data_bits[sel], st))
    result = sink.close() if sink is not None else None
    seen = {(i.offset, i.frame, i.kind, i.detail) for i in batch_issues}
    issues = batch_issues + [i for i in info.issues if (i.offset, i.frame, i.kind, i.detail) not in seen]
    return info, result, events, dump_words, [i.at(info.file, st, pid) for i in issues]


class DecodeSession:
    """One decode of ``sources`` (:func:`recording_sources`; the readable ones, the others listed as
    unreadable): :meth:`run` it with a sink per pass, or none.

    Opening every source happens here (a source that cannot be read at all is listed, with its
    error, in :attr:`unreadable`; :class:`RecordingError` if none can be read). ``progress(done,
    total, step)`` is called as the work advances (``"surveying"``, ``"matching overlaps"``,
    ``"decoding"``, ``"compression dumps"``); the bytes count three passes over the input
    (:attr:`total_bytes`). ``extra_issues`` are issue rows the caller adds (they follow the passes').
    """

    def __init__(self, sources: list[Source], dictionary: Dictionary | None = None, *, mission: str | None = None,
                 match_tolerance_s: float | None = None, workers: int = 2,
                 progress: Callable[[int, int, str], None] | None = None, extra_issues: Iterable[Issue] = (),
                 time_reference: str = "utc", source_note: dict | None = None, mapper: Mapper | None = None):
        if mission is not None:
            check_name(mission, "mission")
        # the engine of the per-recording work (survey, emit): threads, or a cluster (lvdc.decoders.engine)
        self.mapper = mapper or thread_mapper(workers)
        self.readable: list[Source] = []
        self.unreadable: list[dict] = []
        for src in sources:
            try:
                open_source(src).close()
                self.readable.append(src)
            except LvdcError as exc:
                self.unreadable.append({"file": source_name(src), "error": str(exc)})
        if not self.readable:
            raise RecordingError("no readable recording: " + "; ".join(u["error"] for u in self.unreadable))
        self.dictionary, self.mission, self.match_tolerance_s = dictionary, mission, match_tolerance_s
        self.workers = workers
        self.report = progress or (lambda done, total, step: None)
        self.extra_issues = list(extra_issues)
        self.time_reference, self.source_note = time_reference, source_note
        self.total_bytes = 3 * sum(source_size(s) for s in self.readable)

    @classmethod
    def from_pio(cls, log_path: str | Path, definitions_path: str | Path, *, program: str = "AS206RAM",
                 epoch_ns: int | None = None, mission: str | None = None, **kw) -> "DecodeSession":
        """A session over a Virtual AGC yaLVDC PIO log and its definitions TSV.

        The log's telemetry words are one pass (station ``YALV``) timed by the emulator's cycle
        count from ``epoch_ns`` (the GRR instant, ns UTC), read as a recording held in memory
        (:meth:`lvdc.decoders.yalvdc.PioLog.recording`; no file is written). Without ``epoch_ns``
        the time reference is ``"emulator cycles"``. Unparsable lines are issue rows (kind
        ``pio_format``, the line number in ``frame``, the byte offset in the log).
        """
        if mission is not None:
            check_name(mission, "mission")
        d = load_definitions(definitions_path, program)
        log = read_pio_log(log_path, d)
        mission = mission or f"yaLVDC-{program}"
        rec = log.recording(d, str(log_path), mission=mission, source_log=str(log_path), epoch_ns=epoch_ns)
        return cls([rec], d, mission=mission, match_tolerance_s=None, extra_issues=log.issue_rows(str(log_path)),
                   time_reference="utc" if epoch_ns is not None else "emulator cycles",
                   source_note=log.note(log_path, definitions_path, program), **kw)

    def run(self, sink_for: Callable[[PassTarget], PassSink] | None = None) -> Decoding:
        """Decode: ``sink_for(target)`` makes each pass's sink (called on the pass's thread, a
        :class:`PassTarget`); without it the batches are decoded and dropped (events, dumps and issues
        are kept all the same)."""
        total = self.total_bytes
        done = [0]
        lock = threading.Lock()
        step = ["surveying"]
        report = self.report

        def tick(n: int) -> None:
            with lock:
                done[0] += n
                report(min(done[0], total), total, step[0])

        report(0, total, "surveying")
        infos, d, grr_ns = survey(self.readable, self.dictionary, workers=self.workers, progress=tick,
                                  mapper=self.mapper)
        mission, station_of, pid_of, name_issues = _safe_names(infos, self.mission)
        step[0] = "matching overlaps"
        report(min(done[0], total), total, step[0])
        drop, kept = find_duplicates(infos, d, grr_ns, match_tolerance_s=self.match_tolerance_s)
        tick(total // 3)  # the overlap pass re-reads only overlapping passes: count it as one pass
        step[0] = "decoding"
        report(min(done[0], total), total, step[0])
        dump_codes = np.array([d[n].id_code for n in ("CMPH", "CMPD") if n in d], np.int64)
        # passes are independent now: decode them on the engine (threads, or a Dask cluster's
        # workers), then merge their events. Each task gets its own pass's overlap sets and returns
        # its pass's counters (the info it updated: a worker's is a copy)
        tasks = [_PassTask(i, {i.index: drop[i.index]}, {i.index: kept[i.index]}, station_of[i.index],
                           pid_of[i.index]) for i in infos]
        results = largest_first(self.mapper, partial(_emit_one, d=d, grr_ns=grr_ns, mission=mission,
                                                     dump_codes=dump_codes, sink_for=sink_for),
                                tasks, [source_size(i.source or i.path) for i in infos], tick)
        for k, r in enumerate(results):
            infos[k] = r[0]
        results = [r[1:] for r in results]
        events = EventPairer(d)
        dump_words: list[tuple] = []
        sink_results, pass_issues = {}, {}
        for info, (res, ev_pass, dw, iss) in zip(infos, results):
            sink_results[info.index] = res
            events.merge(ev_pass)
            dump_words += dw
            pass_issues[info.index] = iss
        step[0] = "compression dumps"
        report(min(done[0], total), total, step[0])
        dumps, dump_samples, compressed_counts = _dump_samples(dump_words, d, grr_ns)
        issues = list(name_issues)
        for i in infos:
            st, pid = station_of[i.index], pid_of[i.index]
            issues += pass_issues[i.index]
            if not i.dictionary_match:
                issues.append(Issue(0, -1, "dictionary", "decoded with an explicitly given dictionary that differs "
                                    "from the one the recording names", file=i.file, station=st, pass_id=pid))
            if i.station_grr_ns is None:
                issues.append(Issue(0, -1, "clock", "no TASEC time word received: the station clock offset is "
                                    "assumed zero", file=i.file, station=st, pass_id=pid))
        issues += self.extra_issues
        issues += dumps.issue_rows()
        issues += [Issue(0, -1, "unreadable", u["error"], file=u["file"]) for u in self.unreadable]
        cover, gaps = _coverage(infos, grr_ns, pid_of)
        return Decoding(passes=infos, dictionary=d, grr_ns=grr_ns, mission=mission, station_of=station_of,
                        pass_id_of=pid_of, sink_results=sink_results,
                        pass_issue_counts={k: len(v) for k, v in pass_issues.items()}, events=events.finish(),
                        dumps=dumps, dump_samples=dump_samples, compressed_counts=compressed_counts, issues=issues,
                        unreadable=self.unreadable, coverage=cover, gaps=gaps, time_reference=self.time_reference,
                        source_note=self.source_note)


# ---- in memory: the same decode, its batches kept as columns ----

# the columns of Decoded.samples, in order (one element per sample)
SAMPLE_COLUMNS = ("time_ns", "receipt_ns", "t_grr_s", "id_code", "data_bits", "value", "quality", "frame",
                  "byte_offset", "duplicate", "pass_id")
QUARANTINE_COLUMNS = ("byte_offset", "frame", "slot", "receipt_ns", "word", "reason", "pass_id")
_DTYPES = {"time_ns": np.int64, "receipt_ns": np.int64, "t_grr_s": np.float64, "id_code": np.uint16,
           "data_bits": np.uint32, "value": np.float64, "quality": np.uint8, "frame": np.int64,
           "byte_offset": np.int64, "duplicate": bool, "pass_id": object, "slot": np.int16, "word": np.uint64,
           "reason": object}


class _Columns:
    """A pass's batches kept as column parts (:class:`PassSink` of :func:`decode`)."""

    def __init__(self, pass_id: str):
        self.pass_id = pass_id
        self.samples: dict[str, list] = {c: [] for c in SAMPLE_COLUMNS}
        self.quarantine: dict[str, list] = {c: [] for c in QUARANTINE_COLUMNS}

    def write(self, batch: SampleBatch, samples: SampleBatch) -> None:
        for c in SAMPLE_COLUMNS[:-1]:
            self.samples[c].append(getattr(batch, c))
        self.samples["pass_id"].append(np.full(len(batch), self.pass_id, dtype=object))
        q = batch.quarantine
        for c in QUARANTINE_COLUMNS[:-1]:
            self.quarantine[c].append(getattr(q, c))
        self.quarantine["pass_id"].append(np.full(len(q), self.pass_id, dtype=object))

    def close(self) -> "_Columns":
        return self


def _concat(parts: dict[str, list]) -> dict[str, np.ndarray]:
    return {c: np.concatenate(v) if v else np.empty(0, _DTYPES[c]) for c, v in parts.items()}


@dataclass(slots=True)
class Decoded:
    """Recordings decoded in memory (:func:`decode`): what the archive would hold, as arrays.

    ``samples`` maps each of :data:`SAMPLE_COLUMNS` to one array over every received sample of
    every pass (``duplicate`` marks the losing copies the archive keeps in ``duplicates/`` only);
    ``quarantine`` maps :data:`QUARANTINE_COLUMNS` to the quarantined words; ``events`` maps the
    events table's columns (``time_ns``, ``t_grr_s``, ``t_event_grr_s``, ``kind``, ``name``,
    ``code``, ``station``, ``pass_id``) to arrays in the order paired; ``issues`` holds every issue
    row of the archive's ``issues`` table; ``dumps`` is the reassembled compression dump of the
    winning CMPH/CMPD words.
    """

    passes: list[PassInfo]
    dictionary: Dictionary
    grr_ns: int
    samples: dict[str, np.ndarray]
    quarantine: dict[str, np.ndarray]
    issues: list[Issue]
    dumps: DumpResult
    events: dict[str, np.ndarray] = field(default_factory=dict)
    mission: str = ""


_EVENT_COLUMNS = ("time_ns", "t_grr_s", "t_event_grr_s", "kind", "name", "code", "station", "pass_id")


def decode(sources, dictionary: Dictionary | None = None, *, match_tolerance_s: float | None = None,
           workers: int = 1) -> Decoded:
    """Decode station recordings in memory: files, folders of ``*.lvdc``, or recordings as ``bytes``.

    The same decode as the archive (``lvdc decode``, :class:`DecodeSession`), without writing
    anything; meant for small inputs, tests and notebooks (memory grows with the samples). A
    source that cannot be read at all is an ``unreadable`` issue row; :class:`RecordingError`
    if none can be read.

    >>> import lvdc
    >>> r = lvdc.decode(["samples/sa203-bda-clean.lvdc"])  # doctest: +SKIP
    >>> r.passes[0].pass_id, r.samples["value"].size  # doctest: +SKIP
    ('sa203-bda-clean', 391)
    """
    if isinstance(sources, (str, Path, bytes, bytearray, memoryview, MemoryRecording)):
        sources = [sources]
    session = DecodeSession(recording_sources(sources), dictionary, match_tolerance_s=match_tolerance_s,
                            workers=workers)
    r = session.run(lambda target: _Columns(target.info.pass_id))
    samples: dict[str, list] = {c: [] for c in SAMPLE_COLUMNS}
    quarantine: dict[str, list] = {c: [] for c in QUARANTINE_COLUMNS}
    for info in r.passes:
        cols = r.sink_results[info.index]
        for c in SAMPLE_COLUMNS:
            samples[c] += cols.samples[c]
        for c in QUARANTINE_COLUMNS:
            quarantine[c] += cols.quarantine[c]
    events = {c: np.concatenate([np.asarray(ch[c]) for ch in r.events]) if r.events else np.empty(0)
              for c in _EVENT_COLUMNS}
    return Decoded(passes=r.passes, dictionary=r.dictionary, grr_ns=r.grr_ns, samples=_concat(samples),
                   quarantine=_concat(quarantine), issues=r.issues, dumps=r.dumps, events=events, mission=r.mission)

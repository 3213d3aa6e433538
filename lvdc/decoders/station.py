"""Station recordings to telemetry words: frames -> words (parity) -> dictionary values.

:func:`iter_words` streams a recording as batches of column arrays (bounded memory);
:func:`summarize_recording` is what ``lvdc info`` reports. :func:`classify_words` is the one rule
of what a sample is (docs/dev/trust.md section 1), used by both ``lvdc info`` and ``lvdc decode``
so that their counts agree by construction: a non-fill word is a sample, a word of a duplicate
frame (accounted, not a sample), or quarantined with one reason (``parity``, ``unknown_id``,
``untimed_frame``, ``crc_frame``). Words of a frame whose CRC failed are never samples: one odd
parity bit per word cannot tell a good word from a burst of errors (a run of zeroed bytes keeps the
parity of a fill word and reads as TASEC), so they are quarantined with their raw bits and, for a
frame in step after a good frame, their receipt time: kept, never trusted.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from lvdc.errors import DictionaryMismatchError
from lvdc.telemetry.dictionary import Dictionary, default_dictionary
from lvdc.telemetry.recording import (
    FRAME_CRC_FAILED,
    FRAME_DUPLICATE,
    FRAME_GOOD,
    READER_ISSUE_KINDS,
    FrameBatch,
    RecordingReader,
)
from lvdc.decoders._fields import split_words
from lvdc.telemetry.words import FILL_WORD

__all__ = [
    "WORD_SAMPLE",
    "WORD_PARITY",
    "WORD_UNKNOWN_ID",
    "WORD_UNTIMED",
    "WORD_CRC_FRAME",
    "WORD_DUPLICATE_FRAME",
    "QUARANTINE_REASONS",
    "Quarantine",
    "WordBatch",
    "classify_words",
    "iter_words",
    "summarize_recording",
    "check_dictionary",
    "utc_iso",
]

# the class of each non-fill word (docs/dev/trust.md section 1); codes 1..4 index QUARANTINE_REASONS
WORD_SAMPLE, WORD_PARITY, WORD_UNKNOWN_ID, WORD_UNTIMED, WORD_CRC_FRAME, WORD_DUPLICATE_FRAME = 0, 1, 2, 3, 4, 5
QUARANTINE_REASONS = ("parity", "unknown_id", "untimed_frame", "crc_frame")
# reasons as an object array of the three interned strings: 8 bytes a row, where a NumPy str
# column would take 52 (a fully damaged batch quarantines every word)
_REASONS = np.array(("",) + QUARANTINE_REASONS, dtype=object)


def classify_words(status: np.ndarray, timed: np.ndarray, parity_ok: np.ndarray, known: np.ndarray) -> np.ndarray:
    """The class of each non-fill word (uint8, ``WORD_*``), per word of its frame's status and timing.

    One reason per word, the first that applies: a word of a duplicate frame is accounted as such
    (an extra copy, not a sample); a word of a frame at no known time is ``untimed_frame`` (its
    bytes may be misaligned, so its parity or code says nothing: a CRC-failed frame out of step
    is not charged as parity failures); a word of a timed frame whose CRC failed is ``crc_frame``
    (parity cannot vouch for it: see the module docstring); then ``parity``; then ``unknown_id``.
    Everything else is a sample.
    """
    cls = np.where(known, WORD_SAMPLE, WORD_UNKNOWN_ID).astype(np.uint8)
    cls[~parity_ok] = WORD_PARITY
    cls[status == FRAME_CRC_FAILED] = WORD_CRC_FRAME
    cls[~timed] = WORD_UNTIMED
    cls[status == FRAME_DUPLICATE] = WORD_DUPLICATE_FRAME
    return cls


@dataclass(slots=True)
class Quarantine:
    """Quarantined words of one batch, columnar (never one Python object per word).

    ``byte_offset`` (int64, of the word's 5 bytes in the file), ``frame`` (int64 frame counter as
    read), ``slot`` (int16), ``receipt_ns`` (int64 ground time of the slot, ns UTC; -1 where the
    frame is at no known time), ``word`` (uint64, the 40 bits as received) and ``reason`` (str,
    one of :data:`QUARANTINE_REASONS`, in an object array).
    """

    byte_offset: np.ndarray
    frame: np.ndarray
    slot: np.ndarray
    receipt_ns: np.ndarray
    word: np.ndarray
    reason: np.ndarray

    def __len__(self) -> int:
        return int(self.word.size)

    @property
    def raw(self) -> np.ndarray:
        """The 5 bytes of each word as received, (n, 5) uint8, most significant first."""
        return self.word.astype(">u8").view(np.uint8).reshape(-1, 8)[:, 3:]

    def counts(self) -> dict[str, int]:
        """Rows per reason (every reason listed)."""
        return {r: int(np.count_nonzero(self.reason == r)) for r in QUARANTINE_REASONS}

    @classmethod
    def empty(cls) -> "Quarantine":
        return cls(np.empty(0, np.int64), np.empty(0, np.int64), np.empty(0, np.int16), np.empty(0, np.int64),
                   np.empty(0, np.uint64), np.empty(0, object))


class WordBatch:
    """Non-fill words of one frame batch, as parallel arrays (one element per word).

    ``word`` (uint64, the 40-bit word), ``id_code`` (uint16), ``data_bits`` (uint32), ``valid``
    and ``parity_ok`` (bool) and ``value`` (float64, NaN for unknown codes) are computed when the
    batch is made; the per-word frame columns (``frame``, ``slot``, ``byte_offset``, ``t_ns``,
    ``frame_status``, ``frame_crc_ok``) are derived from :attr:`frames` on first access, so a
    consumer that does not need them does not pay for them. ``word_class`` (uint8, ``WORD_*``) is
    :func:`classify_words` of each word; :attr:`quarantine` the quarantined words as columns;
    :attr:`issues` the reader's issue rows raised while reading this batch.
    """

    __slots__ = ("frames", "_index", "_slots", "_period", "word", "id_code", "data_bits", "valid",
                 "parity_ok", "value", "word_class", "all_samples", "_cache")

    def __init__(self, frames: FrameBatch, index: np.ndarray | None, word, id_code, data_bits, valid,
                 parity_ok, value, period_ns: int, word_class: np.ndarray | None = None):
        self.frames = frames
        self._index = index  # flat indices of the kept slots, or None when every slot is kept
        self._slots = frames.words.shape[1]
        self._period = period_ns
        self.word, self.id_code, self.data_bits = word, id_code, data_bits
        self.valid, self.parity_ok, self.value = valid, parity_ok, value
        self.word_class = np.zeros(word.size, np.uint8) if word_class is None else word_class
        self.all_samples = not bool(self.word_class.any())
        self._cache: dict = {}

    @property
    def issues(self) -> list:
        return self.frames.issues

    @property
    def sample(self) -> np.ndarray:
        """True where the word is a sample (docs/dev/trust.md section 1)."""
        return self.word_class == WORD_SAMPLE

    @property
    def quarantine(self) -> Quarantine:
        """The quarantined words of this batch, as columns."""
        if "q" not in self._cache:
            c = self.word_class
            sel = np.flatnonzero((c >= WORD_PARITY) & (c <= WORD_CRC_FRAME)) if not self.all_samples else None
            if sel is None or not sel.size:
                self._cache["q"] = Quarantine.empty()
            else:
                if sel.size == c.size:  # every word quarantined (a fully damaged batch): no copies
                    def pick(a):
                        return a
                else:
                    def pick(a):
                        return a[sel]
                reason = pick(c)
                untimed = reason == WORD_UNTIMED
                frame, off, t_ns = self.frame_columns(None if sel.size == c.size else sel)
                t = np.full(reason.size, -1, np.int64) if untimed.all() else np.where(untimed, -1, t_ns)
                self._cache["q"] = Quarantine(off, frame, pick(self.slot), t, pick(self.word), _REASONS[reason])
        return self._cache["q"]

    def __len__(self) -> int:
        return int(self.word.size)

    def _frame_row(self) -> np.ndarray:
        if "row" not in self._cache:
            if self._index is None:
                self._cache["row"] = np.repeat(np.arange(len(self.frames)), self._slots)
            else:
                self._cache["row"] = self._index // self._slots
        return self._cache["row"]

    @property
    def slot(self) -> np.ndarray:
        """Slot of each word in its frame (int16)."""
        if "slot" not in self._cache:
            if self._index is None:
                s = np.tile(np.arange(self._slots, dtype=np.int16), len(self.frames))
            else:
                s = (self._index % self._slots).astype(np.int16)
            self._cache["slot"] = s
        return self._cache["slot"]

    @property
    def frame(self) -> np.ndarray:
        """Frame counter of each word (as read; untrusted where the frame's CRC failed)."""
        return self.frame_columns(None)[0]

    @property
    def byte_offset(self) -> np.ndarray:
        """File offset of each word's 5 bytes (int64)."""
        return self.frame_columns(None)[1]

    @property
    def t_ns(self) -> np.ndarray:
        """Ground time of each word, ns UTC: frame time tag + slot x word period (int64)."""
        return self.frame_columns(None)[2]

    def frame_columns(self, sel: np.ndarray | None, shift_ns: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(frame, byte_offset, t_ns - shift_ns)`` of the words ``sel`` (indices into this batch's
        words; None: every word), int64 each: each column written once from the per-frame arrays.

        The emit pass's temporaries (issue 17): the properties gathered a row and a slot index per
        word, then the frame's value per word, then added (1-2.5 s of a 50 M-word archive under
        cProfile). Where every slot is kept and all words are asked for, each column is a
        broadcast of the frames' values against the slots' (no index at all); otherwise the words'
        positions in the frame grid give their rows and slots, computed for ``sel`` only.
        """
        f = self.frames
        slots = self._slots
        # byte offset of a slot within its frame: sync (4), counter (4), time tag (8), 5 bytes a slot
        in_frame = 16 + 5 * np.arange(slots, dtype=np.int64)
        after = np.arange(slots, dtype=np.int64) * self._period
        if self._index is None and sel is None:
            n = len(f)
            frame = np.repeat(f.counter, slots)
            off = np.add(f.offset[:, None], in_frame[None, :]).reshape(n * slots)
            t = f.time_ns - shift_ns if shift_ns else f.time_ns
            return frame, off, np.add(t[:, None], after[None, :]).reshape(n * slots)
        pos = (self._index if sel is None else self._index[sel]) if self._index is not None else sel
        row = pos // slots
        slot = pos - row * slots
        t = f.time_ns[row]
        if shift_ns:
            t -= shift_ns
        t += after[slot]
        return f.counter[row], f.offset[row] + in_frame[slot], t

    @property
    def frame_status(self) -> np.ndarray:
        """FRAME_GOOD, FRAME_DUPLICATE (an extra copy) or FRAME_CRC_FAILED, per word."""
        return self.frames.status[self._frame_row()]

    @property
    def frame_crc_ok(self) -> np.ndarray:
        return self.frames.crc_ok[self._frame_row()]


def check_dictionary(reader: RecordingReader, dictionary: Dictionary | None) -> tuple[Dictionary, bool]:
    """The dictionary to decode with, and whether it is the one the recording names.

    With ``dictionary=None`` the packaged one is used and must match the recording's name and
    hash, or :class:`DictionaryMismatchError` is raised. An explicitly given dictionary is used
    even when it differs (the caller asked for it); the flag says so.
    """
    h = reader.header
    d = dictionary or default_dictionary()
    match = d.name == h.dictionary_name and d.sha256 == h.dictionary_sha256
    if dictionary is None and not match:
        raise DictionaryMismatchError(
            f"{reader.name}: recorded with dictionary {h.dictionary_name!r} sha256 {h.dictionary_sha256[:16]}…, "
            f"but the packaged dictionary is {d.name!r} sha256 {d.sha256[:16]}…; pass the matching "
            "dictionary explicitly (--dictionary FILE)"
        )
    return d, match


def iter_words(reader: RecordingReader, dictionary: Dictionary) -> Iterator[WordBatch]:
    """Stream the non-fill words of a recording, each classified by :func:`classify_words`.

    Per-word trouble is data: quarantined words are columns of each batch (:attr:`WordBatch.quarantine`),
    never issue rows or exceptions.
    """
    period = reader.header.word_period_ns
    tables = dictionary.decode_tables()
    for fb in reader:
        # fill, fields, parity, membership and value in one pass (lvdc.decoders._fields)
        index, word, id_code, data_bits, valid, parity_ok, value, clean = split_words(
            fb.words.reshape(-1), FILL_WORD, *tables)
        if clean and not fb.status.any():  # status 0 is FRAME_GOOD
            cls = None  # the clean case: every word a sample
        else:
            row = np.repeat(np.arange(len(fb)), fb.words.shape[1])
            row = row if index is None else row[index]
            cls = classify_words(fb.status[row], fb.timed[row], parity_ok, dictionary.known(id_code))
        yield WordBatch(fb, index, word, id_code, data_bits, valid, parity_ok, value, period, cls)


_EPOCH = dt.datetime(1970, 1, 1, tzinfo=dt.timezone.utc)


def utc_iso(t_ns: int | None) -> str | None:
    """ISO 8601 UTC with nanoseconds; a time outside the calendar ``datetime`` covers (years
    1..9999) is written as its plain figure, ``"<t_ns> ns"`` (a header may hold any int64 and
    metadata any integer)."""
    if t_ns is None:
        return None
    t_ns = int(t_ns)
    try:
        d = _EPOCH + dt.timedelta(seconds=t_ns // 1_000_000_000)
    except OverflowError:
        return f"{t_ns} ns"
    return (f"{d.year:04d}-{d.month:02d}-{d.day:02d}T{d.hour:02d}:{d.minute:02d}:{d.second:02d}"
            f".{t_ns % 1_000_000_000:09d}Z")


def summarize_recording(path: str | Path, dictionary: Dictionary | None = None) -> dict:
    """Everything ``lvdc info`` reports about one recording, as a JSON-ready dict.

    Words are counted by :func:`classify_words`, the rule ``lvdc decode`` uses; nothing is kept per
    word or per issue row, so the memory is bounded whatever the damage (docs/dev/trust.md section 2).
    ``status`` is ``"clean"`` when no issue row was raised and no word quarantined, else ``"anomalies"``.
    Raises :class:`~lvdc.errors.RecordingError` only when the file cannot be read at all.
    """
    with RecordingReader(path, keep_issues=False) as reader:
        d = dictionary or default_dictionary()
        match = d.name == reader.header.dictionary_name and d.sha256 == reader.header.dictionary_sha256
        counts = np.zeros(4096, dtype=np.int64)
        parity_by_id = np.zeros(4096, dtype=np.int64)
        by_class = np.zeros(WORD_DUPLICATE_FRAME + 1, dtype=np.int64)
        n_words = n_bad_frame_words = n_recovered = n_invalid = 0
        slots_total = 0
        first_ns = last_ns = None
        prev_time = prev_counter = None
        time_gaps: list[dict] = []
        gap_threshold_ns = int(1.5 * reader.header.frame_period_ns)
        for b in iter_words(reader, d):
            status = b.frame_status
            sample = b.sample
            bad = status == FRAME_CRC_FAILED
            n_words += int(np.count_nonzero(status == FRAME_GOOD))
            n_bad_frame_words += int(np.count_nonzero(bad))
            n_recovered += int(np.count_nonzero(bad & sample))
            n_invalid += int(np.count_nonzero(sample & ~b.valid))
            by_class += np.bincount(b.word_class, minlength=by_class.size)
            counts += np.bincount(b.id_code[sample], minlength=4096)
            parity_by_id += np.bincount(b.id_code[b.word_class == WORD_PARITY], minlength=4096)
            fb = b.frames
            fgood = fb.status == FRAME_GOOD
            slots_total += int(fgood.sum()) * reader.header.slots_per_frame
            t = fb.time_ns[fgood]
            c = fb.counter[fgood]
            if not t.size:
                continue
            if first_ns is None:
                first_ns = int(t[0])
            last_ns = max(last_ns or int(t[-1]), int(t.max()))
            tt = np.concatenate(([prev_time], t)) if prev_time is not None else t
            cc = np.concatenate(([prev_counter], c)) if prev_counter is not None else c
            big = np.flatnonzero(np.diff(tt) > gap_threshold_ns)
            for k in big.tolist():
                time_gaps.append({
                    "after_frame": int(cc[k]), "before_frame": int(cc[k + 1]),
                    "start_utc": utc_iso(int(tt[k])), "end_utc": utc_iso(int(tt[k + 1])),
                    "duration_s": (int(tt[k + 1]) - int(tt[k])) / 1e9,
                })
            prev_time, prev_counter = int(t[-1]), int(c[-1])
        stats = reader.stats
        h = reader.header
    by_kind = {k: int(stats.issues.get(k, 0)) for k in READER_ISSUE_KINDS}
    quarantine = {r: int(by_class[k + 1]) for k, r in enumerate(QUARANTINE_REASONS)}
    words_by_id = []
    for code in np.flatnonzero((counts > 0) | (parity_by_id > 0)).tolist():
        m = d.get(code)
        words_by_id.append({
            "id_octal": f"{code:04o}", "name": m.name if m else None, "count": int(counts[code]),
            "parity_failures": int(parity_by_id[code]),
        })
    frame_end_ns = None if last_ns is None else last_ns + h.frame_period_ns
    frames_total = stats.frames_good + stats.frames_bad + stats.frames_missing
    anomalies = any(by_kind.values()) or any(quarantine.values())
    return {
        "file": str(path),
        "format_version": h.version,
        "station": h.station,
        "acquisition_utc": utc_iso(h.acquisition_ns),
        "dictionary": {"name": h.dictionary_name, "sha256": h.dictionary_sha256, "decoded_with": d.name,
                       "match": match},
        "slots_per_frame": h.slots_per_frame,
        "word_period_ns": h.word_period_ns,
        "metadata": h.metadata,
        "time_span": {"first_utc": utc_iso(first_ns), "end_utc": utc_iso(frame_end_ns),
                      "duration_s": None if first_ns is None else (frame_end_ns - first_ns) / 1e9},
        "frames": {"total": frames_total, "good": stats.frames_good, "bad": stats.frames_bad,
                   "missing": stats.frames_missing, "duplicated": stats.frames_duplicated,
                   "truncated": stats.frames_truncated, "first_counter": stats.first_counter,
                   "last_counter": stats.last_counter},
        "words": {"slots_in_good_frames": slots_total, "in_good_frames": n_words,
                  "in_bad_frames": n_bad_frame_words, "recovered_from_bad_frames": n_recovered,
                  "samples": int(by_class[WORD_SAMPLE]), "in_duplicate_frames": int(by_class[WORD_DUPLICATE_FRAME]),
                  "quarantined": int(sum(quarantine.values())),
                  "parity_failures": quarantine["parity"], "invalid_flag": n_invalid,
                  "unknown_id": quarantine["unknown_id"], "untimed_frame": quarantine["untimed_frame"],
                  "crc_frame": quarantine["crc_frame"]},
        "quarantine": quarantine,
        "words_by_id": words_by_id,
        "crc_failures": by_kind["crc"],
        "sync_losses": stats.sync_losses,
        "gaps": time_gaps,
        "issues": by_kind,
        "bytes": {"read": stats.bytes_read, "header": stats.header_bytes, "in_frames": stats.bytes_in_frames,
                  "unframed": stats.bytes_unframed},
        "status": "anomalies" if anomalies else "clean",
    }

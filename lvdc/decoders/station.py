"""Station recordings to telemetry words: frames -> words (parity) -> dictionary values.

:func:`iter_words` streams a recording as batches of column arrays (bounded memory);
:func:`summarize_recording` is what ``lvdc info`` reports. Words from frames whose CRC failed are
kept when their own parity checks, flagged ``frame_crc_ok = False``: good data next to bad is kept,
and the caller decides how far to trust it.
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path
from typing import Iterator

import numpy as np

from lvdc.errors import DictionaryMismatchError
from lvdc.telemetry.dictionary import Dictionary, default_dictionary
from lvdc.telemetry.recording import (
    FRAME_CRC_FAILED,
    FRAME_GOOD,
    ISSUE_KINDS,
    FrameBatch,
    Issue,
    RecordingReader,
)
from lvdc.telemetry.words import FILL_WORD, split_fields

__all__ = ["WordBatch", "iter_words", "summarize_recording", "check_dictionary", "utc_iso"]


class WordBatch:
    """Non-fill words of one frame batch, as parallel arrays (one element per word).

    ``word`` (uint64, the 40-bit word), ``id_code`` (uint16), ``data_bits`` (uint32), ``valid``
    and ``parity_ok`` (bool) and ``value`` (float64, NaN for unknown codes) are computed when the
    batch is made; the per-word frame columns (``frame``, ``slot``, ``byte_offset``, ``t_ns``,
    ``frame_status``, ``frame_crc_ok``) are derived from :attr:`frames` on first access, so a
    consumer that does not need them does not pay for them.
    """

    __slots__ = ("frames", "_index", "_slots", "_period", "word", "id_code", "data_bits", "valid",
                 "parity_ok", "value", "_cache")

    def __init__(self, frames: FrameBatch, index: np.ndarray | None, word, id_code, data_bits, valid,
                 parity_ok, value, period_ns: int):
        self.frames = frames
        self._index = index  # flat indices of the kept slots, or None when every slot is kept
        self._slots = frames.words.shape[1]
        self._period = period_ns
        self.word, self.id_code, self.data_bits = word, id_code, data_bits
        self.valid, self.parity_ok, self.value = valid, parity_ok, value
        self._cache: dict = {}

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
        return self.frames.counter[self._frame_row()]

    @property
    def byte_offset(self) -> np.ndarray:
        """File offset of each word's 5 bytes (int64)."""
        return self.frames.offset[self._frame_row()] + 16 + 5 * self.slot.astype(np.int64)

    @property
    def t_ns(self) -> np.ndarray:
        """Ground time of each word, ns UTC: frame time tag + slot x word period (int64)."""
        return self.frames.time_ns[self._frame_row()] + self.slot.astype(np.int64) * self._period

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
    """Stream the words of a recording; parity failures are appended to ``reader.issues``."""
    period = reader.header.word_period_ns
    for fb in reader:
        w = fb.words.reshape(-1)
        keep = w != FILL_WORD
        index = None if keep.all() else np.flatnonzero(keep)
        word = w if index is None else w[index]
        id_code, data_bits, valid, parity_ok = split_fields(word)
        batch = WordBatch(fb, index, word, id_code, data_bits, valid, parity_ok,
                          dictionary.decode(id_code, data_bits), period)
        if not parity_ok.all():
            bad = np.flatnonzero(~parity_ok)
            offs, frames, slots = batch.byte_offset[bad], batch.frame[bad], batch.slot[bad]
            for j, off, fr, sl in zip(bad.tolist(), offs.tolist(), frames.tolist(), slots.tolist()):
                wj = int(word[j])
                reader.issues.append(Issue(off, fr, "parity", f"odd-parity check failed in slot {sl} (word {wj:010x})",
                                           5, wj.to_bytes(5, "big")))
        yield batch


def utc_iso(t_ns: int | None) -> str | None:
    if t_ns is None:
        return None
    d = dt.datetime.fromtimestamp(t_ns // 1_000_000_000, tz=dt.timezone.utc)
    return d.strftime("%Y-%m-%dT%H:%M:%S") + f".{t_ns % 1_000_000_000:09d}Z"


def summarize_recording(path: str | Path, dictionary: Dictionary | None = None) -> dict:
    """Everything ``lvdc info`` reports about one recording, as a JSON-ready dict.

    ``status`` is ``"clean"`` when no issue row was raised, else ``"anomalies"``.
    Raises :class:`~lvdc.errors.RecordingError` only when the file cannot be read at all.
    """
    with RecordingReader(path) as reader:
        d = dictionary or default_dictionary()
        match = d.name == reader.header.dictionary_name and d.sha256 == reader.header.dictionary_sha256
        counts = np.zeros(4096, dtype=np.int64)
        parity_by_id = np.zeros(4096, dtype=np.int64)
        n_words = n_bad_frame_words = n_recovered = n_parity = n_invalid = n_unknown = 0
        slots_total = 0
        first_ns = last_ns = None
        prev_time = prev_counter = None
        time_gaps: list[dict] = []
        gap_threshold_ns = int(1.5 * reader.header.frame_period_ns)
        for b in iter_words(reader, d):
            pass_ok = b.parity_ok
            good = b.frame_status == FRAME_GOOD
            bad = b.frame_status == FRAME_CRC_FAILED
            trusted = good & pass_ok
            n_words += int(good.sum())
            n_bad_frame_words += int(bad.sum())
            n_recovered += int((bad & pass_ok).sum())
            n_parity += int((~pass_ok & (good | bad)).sum())
            n_invalid += int((trusted & ~b.valid).sum())
            n_unknown += int((trusted & ~d.known(b.id_code)).sum())
            counts += np.bincount(b.id_code[trusted], minlength=4096)
            parity_by_id += np.bincount(b.id_code[~pass_ok & (good | bad)], minlength=4096)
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
        issues = reader.issues
        h = reader.header
    by_kind = {k: 0 for k in ISSUE_KINDS}
    for i in issues:
        by_kind[i.kind] = by_kind.get(i.kind, 0) + 1
    words_by_id = []
    for code in np.flatnonzero((counts > 0) | (parity_by_id > 0)).tolist():
        m = d.get(code)
        words_by_id.append({
            "id_octal": f"{code:04o}", "name": m.name if m else None, "count": int(counts[code]),
            "parity_failures": int(parity_by_id[code]),
        })
    frame_end_ns = None if last_ns is None else last_ns + h.frame_period_ns
    frames_total = stats.frames_good + stats.frames_bad + stats.frames_missing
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
                  "parity_failures": n_parity, "invalid_flag": n_invalid, "unknown_id": n_unknown},
        "words_by_id": words_by_id,
        "crc_failures": by_kind.get("crc", 0),
        "sync_losses": stats.sync_losses,
        "gaps": time_gaps,
        "issues": by_kind,
        "bytes": {"read": stats.bytes_read, "header": stats.header_bytes, "in_frames": stats.bytes_in_frames,
                  "unframed": stats.bytes_unframed},
        "status": "clean" if not issues else "anomalies",
    }

"""The station recording format (``.lvdc``): what one ground station recorded during one pass.

The byte-by-byte specification is ``docs/FORMAT.md`` (format version 1); this module is its only
implementation, used both to write (simulator, downlink) and to read (decoders, ``lvdc info``).

Layout: a header (magic, version, station, acquisition time, frame geometry, the dictionary's
name and SHA-256, free JSON metadata, header CRC-32), then fixed-size PCM minor frames::

    sync (4)  counter (4)  ground time tag ns UTC (8)  N x 40-bit word slots (5N)  CRC-32 (4)

The sync pattern is the CCSDS attached sync marker 0x1ACFFC1D (CCSDS 131.0-B, section 9), chosen
for its low autocorrelation sidelobes. The reader (:class:`RecordingReader`) streams in bounded
memory, resynchronises on the next sync marker whose frame checks (CRC, or a second sync one frame
later), and accounts for every byte: in a frame (good, CRC-failed or truncated) or in an issue row.
"""

from __future__ import annotations

import bisect
import json
import os
import struct
import tempfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, Iterator

import numpy as np

from lvdc.errors import (
    NotARecordingError,
    RecordingError,
    TruncatedRecordingError,
    UnsupportedVersionError,
    WordError,
)
from lvdc.telemetry._crc import crc32_frames
from lvdc.telemetry.words import FILL_WORD

__all__ = [
    "MAGIC",
    "FORMAT_VERSION",
    "SYNC",
    "DEFAULT_SLOTS",
    "DEFAULT_WORD_PERIOD_NS",
    "RecordingHeader",
    "FRAME_GOOD",
    "FRAME_DUPLICATE",
    "FRAME_CRC_FAILED",
    "Issue",
    "FrameBatch",
    "RecordingStats",
    "RecordingWriter",
    "RecordingReader",
    "frame_size",
    "pack_frames",
    "frames_for_words",
    "write_recording",
]

MAGIC = b"\x8aLVDC\r\n\x1a"  # high bit, name, CR LF, ^Z: catches 7-bit and text-mode damage (as PNG)
FORMAT_VERSION = 1
SYNC = b"\x1a\xcf\xfc\x1d"  # CCSDS attached sync marker
SYNC_U32 = 0x1ACFFC1D
DEFAULT_SLOTS = 64
# the LVDA's discrete output multiplexer sends one 40-bit word every 4.167 ms (lvdc-telemetry.md)
DEFAULT_WORD_PERIOD_NS = 4_166_667
FRAME_OVERHEAD = 4 + 4 + 8 + 4
_FIXED = struct.Struct(">8sHI4sqHI")  # magic, version, header length, station, acq ns, slots, period
MAX_SLOTS = 4096
MAX_METADATA_BYTES = 1 << 20


def frame_size(slots: int) -> int:
    """Bytes in one frame of ``slots`` word slots."""
    return FRAME_OVERHEAD + 5 * slots


@dataclass(frozen=True, slots=True, kw_only=True)
class RecordingHeader:
    """The recording header (docs/FORMAT.md, section 2)."""

    station: str
    acquisition_ns: int
    dictionary_name: str
    dictionary_sha256: str
    slots_per_frame: int = DEFAULT_SLOTS
    word_period_ns: int = DEFAULT_WORD_PERIOD_NS
    metadata: dict = field(default_factory=dict)
    version: int = FORMAT_VERSION

    @property
    def frame_bytes(self) -> int:
        return frame_size(self.slots_per_frame)

    @property
    def frame_period_ns(self) -> int:
        return self.slots_per_frame * self.word_period_ns

    def pack(self) -> bytes:
        st = self.station.encode("ascii")
        if not 1 <= len(st) <= 4 or not self.station.isprintable():
            raise RecordingError(f"station code must be 1-4 printable ASCII characters, found {self.station!r}")
        if not 1 <= self.slots_per_frame <= MAX_SLOTS:
            raise RecordingError(f"slots_per_frame must be 1..{MAX_SLOTS}, found {self.slots_per_frame}")
        if not 1 <= self.word_period_ns < 2**32:
            raise RecordingError(f"word_period_ns must be 1..2**32-1, found {self.word_period_ns}")
        name = self.dictionary_name.encode("utf-8")
        if not 1 <= len(name) <= 255:
            raise RecordingError("dictionary name must be 1-255 bytes of UTF-8")
        digest = bytes.fromhex(self.dictionary_sha256)
        if len(digest) != 32:
            raise RecordingError("dictionary_sha256 must be 64 hex digits")
        meta = json.dumps(self.metadata, sort_keys=True, separators=(",", ":")).encode("utf-8")
        if len(meta) > MAX_METADATA_BYTES:
            raise RecordingError(f"metadata is {len(meta)} bytes; at most {MAX_METADATA_BYTES}")
        length = _FIXED.size + 1 + len(name) + 32 + 4 + len(meta) + 4
        body = (
            _FIXED.pack(MAGIC, self.version, length, st.ljust(4), self.acquisition_ns,
                        self.slots_per_frame, self.word_period_ns)
            + bytes([len(name)]) + name + digest + struct.pack(">I", len(meta)) + meta
        )
        return body + struct.pack(">I", zlib.crc32(body))

    @classmethod
    def unpack_from(cls, f: BinaryIO) -> "RecordingHeader":
        """Read and check a header from the start of ``f``."""
        fixed = f.read(_FIXED.size)
        if len(fixed) < len(MAGIC) or fixed[: len(MAGIC)] != MAGIC:
            if len(fixed) < len(MAGIC) and MAGIC.startswith(fixed) and fixed:
                raise TruncatedRecordingError(f"file ends inside the magic number (byte {len(fixed)} of 8)")
            raise NotARecordingError(
                f"not an lvdc station recording: expected magic {MAGIC!r} at byte 0, found {fixed[:8]!r}"
            )
        if len(fixed) < _FIXED.size:
            raise TruncatedRecordingError(f"header cut short at byte {len(fixed)} (fixed part is {_FIXED.size} bytes)")
        magic, version, length, station, acq, slots, period = _FIXED.unpack(fixed)
        if version != FORMAT_VERSION:
            raise UnsupportedVersionError(f"recording format version {version}; this reader knows version {FORMAT_VERSION}")
        if length < _FIXED.size + 41 or length > _FIXED.size + 41 + 255 + MAX_METADATA_BYTES:
            raise RecordingError(f"header length {length} at byte 10 is impossible (expected {_FIXED.size + 41}..)")
        rest = f.read(length - _FIXED.size)
        if len(rest) < length - _FIXED.size:
            raise TruncatedRecordingError(
                f"header cut short: {len(fixed) + len(rest)} of {length} bytes present"
            )
        body, crc = fixed + rest[:-4], struct.unpack(">I", rest[-4:])[0]
        if zlib.crc32(body) != crc:
            raise RecordingError(
                f"header CRC-32 mismatch at byte {length - 4}: stored {crc:08x}, computed {zlib.crc32(body):08x}"
            )
        if not 1 <= slots <= MAX_SLOTS:
            raise RecordingError(f"slots_per_frame {slots} at byte 26 outside 1..{MAX_SLOTS}")
        nlen = rest[0]
        name = rest[1 : 1 + nlen]
        digest = rest[1 + nlen : 33 + nlen]
        (mlen,) = struct.unpack(">I", rest[33 + nlen : 37 + nlen])
        meta_raw = rest[37 + nlen : 37 + nlen + mlen]
        if 37 + nlen + mlen + 4 != len(rest):
            raise RecordingError(f"header fields ({37 + nlen + mlen + 4 + _FIXED.size} bytes) disagree with header length {length}")
        try:
            meta = json.loads(meta_raw.decode("utf-8")) if mlen else {}
            name_s = name.decode("utf-8")
            station_s = station.decode("ascii").rstrip()
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise RecordingError(f"header text fields are not valid UTF-8 / JSON: {exc}") from exc
        return cls(
            station=station_s, acquisition_ns=acq, dictionary_name=name_s, dictionary_sha256=digest.hex(),
            slots_per_frame=slots, word_period_ns=period, metadata=meta, version=version,
        )


@dataclass(frozen=True, slots=True)
class Issue:
    """Something in a recording that could not be decoded or trusted (DESIGN.md, "Issues").

    ``offset`` is the byte offset in the file, ``frame`` the frame counter concerned (-1 if
    unknown), ``length`` the bytes concerned, ``raw`` up to :data:`RAW_KEEP` of them.
    """

    offset: int
    frame: int
    kind: str
    detail: str
    length: int = 0
    raw: bytes = b""


RAW_KEEP = 4096
FRAME_GOOD, FRAME_DUPLICATE, FRAME_CRC_FAILED = 0, 1, 2

# issue kinds, in the order `lvdc info` lists them
ISSUE_KINDS = ("crc", "sync_lost", "garbage", "truncated", "missing", "duplicate", "out_of_order", "parity")


@dataclass(slots=True)
class FrameBatch:
    """Frames read from one buffer of the file (good and CRC-failed alike).

    Arrays have one row per frame; ``words`` is (frames, slots) of 40-bit words in uint64;
    ``status`` is :data:`FRAME_GOOD`, :data:`FRAME_DUPLICATE` or :data:`FRAME_CRC_FAILED`.
    """

    offset: np.ndarray
    counter: np.ndarray
    time_ns: np.ndarray
    crc_ok: np.ndarray
    words: np.ndarray
    status: np.ndarray

    def __len__(self) -> int:
        return int(self.offset.size)


@dataclass(slots=True)
class RecordingStats:
    """Running totals; they reconcile: ``header_bytes + bytes_in_frames + bytes_unframed == bytes_read``.

    Every frame slot between the first and last counter is good, bad (CRC failed, damaged sync
    or truncated) or missing; ``frames_duplicated`` counts extra copies on top.
    """

    bytes_read: int = 0
    header_bytes: int = 0
    bytes_in_frames: int = 0
    bytes_unframed: int = 0
    frames_good: int = 0
    frames_bad: int = 0
    frames_truncated: int = 0
    frames_missing: int = 0
    frames_duplicated: int = 0
    sync_losses: int = 0
    first_counter: int | None = None
    last_counter: int | None = None

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__slots__}


def pack_frames(header: RecordingHeader, counter, time_ns, words) -> bytes:
    """Pack frames (vectorized): ``words`` is (frames, slots) uint64 40-bit words."""
    w = np.asarray(words, dtype=np.uint64)
    n_frames, slots = w.shape
    if slots != header.slots_per_frame:
        raise RecordingError(f"frames have {slots} slots; the header says {header.slots_per_frame}")
    if w.size and int(w.max()) >> 40:
        raise WordError("a telemetry word is wider than 40 bits")
    fb = header.frame_bytes
    out = np.empty((n_frames, fb), dtype=np.uint8)
    out[:, 0:4] = np.frombuffer(SYNC, dtype=np.uint8)
    out[:, 4:8] = np.asarray(counter, dtype=">u4").view(np.uint8).reshape(n_frames, 4)
    out[:, 8:16] = np.asarray(time_ns, dtype=">i8").view(np.uint8).reshape(n_frames, 8)
    be = w.astype(">u8").view(np.uint8).reshape(n_frames, slots, 8)[:, :, 3:]
    out[:, 16 : 16 + 5 * slots] = be.reshape(n_frames, 5 * slots)
    mv = memoryview(out.reshape(-1))
    crc = np.fromiter(
        (zlib.crc32(mv[i * fb + 4 : (i + 1) * fb - 4]) for i in range(n_frames)), dtype=np.uint32, count=n_frames
    )
    out[:, fb - 4 :] = crc.astype(">u4").view(np.uint8).reshape(n_frames, 4)
    return out.tobytes()


def frames_for_words(header: RecordingHeader, t_ns, words, *, start_ns: int | None = None, end_ns: int | None = None):
    """Lay time-tagged words into the slots of a continuous frame stream.

    Each word goes into the first slot whose time (frame time + slot x word period) is at or after
    its own time: the ground receives a word after the LVDC sends it, never before. A word whose
    slot is taken moves to the next free slot. Frames run continuously from ``start_ns`` (default: the first word)
    to ``end_ns``; empty slots hold the fill word.

    Returns ``(counter, frame_time_ns, words2d)``.
    """
    t = np.asarray(t_ns, dtype=np.int64)
    w = np.asarray(words, dtype=np.uint64)
    order = np.argsort(t, kind="stable")
    t, w = t[order], w[order]
    start = int(t[0]) if start_ns is None else int(start_ns)
    if t.size and t[0] < start:
        raise RecordingError("a word precedes the start of the recording")
    period = header.word_period_ns
    slot = -((start - t) // period)  # ceil((t - start) / period)
    # resolve collisions: slot_i = max(slot_i, slot_{i-1} + 1), vectorized as a running maximum
    idx = np.arange(slot.size, dtype=np.int64)
    slot = np.maximum.accumulate(slot - idx) + idx if slot.size else slot
    last = int(slot[-1]) + 1 if slot.size else 0
    if end_ns is not None:
        last = max(last, -(-(int(end_ns) - start) // period))
    n_frames = max(1, -(-last // header.slots_per_frame))
    grid = np.full(n_frames * header.slots_per_frame, FILL_WORD, dtype=np.uint64)
    grid[slot] = w
    counter = np.arange(n_frames, dtype=np.uint32)
    times = start + counter.astype(np.int64) * header.frame_period_ns
    return counter, times, grid.reshape(n_frames, header.slots_per_frame)


class _IntervalSet:
    """Frame counters seen so far, as merged closed intervals: bounded memory for long recordings."""

    __slots__ = ("lo", "hi")

    def __init__(self) -> None:
        self.lo: list[int] = []
        self.hi: list[int] = []

    def __contains__(self, c: int) -> bool:
        k = bisect.bisect_right(self.lo, c) - 1
        return k >= 0 and c <= self.hi[k]

    def add_range(self, a: int, b: int) -> None:
        k = bisect.bisect_right(self.lo, a) - 1
        if k >= 0 and self.hi[k] >= a - 1:
            self.hi[k] = max(self.hi[k], b)
        else:
            k += 1
            self.lo.insert(k, a)
            self.hi.insert(k, b)
        while k + 1 < len(self.lo) and self.lo[k + 1] <= self.hi[k] + 1:
            self.hi[k] = max(self.hi[k], self.hi.pop(k + 1))
            self.lo.pop(k + 1)


class RecordingWriter:
    """Write a recording atomically: frames go to a temporary file renamed into place on close."""

    def __init__(self, path: str | Path, header: RecordingHeader):
        self.path = Path(path)
        self.header = header
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".tmp", dir=self.path.parent)
        self._tmp = Path(tmp)
        self._f = os.fdopen(fd, "wb")
        self._f.write(header.pack())
        self.frames_written = 0

    def write_frames(self, counter, time_ns, words) -> None:
        data = pack_frames(self.header, counter, time_ns, words)
        self._f.write(data)
        self.frames_written += len(data) // self.header.frame_bytes

    def close(self) -> None:
        if self._f.closed:
            return
        self._f.flush()
        os.fsync(self._f.fileno())
        self._f.close()
        os.replace(self._tmp, self.path)

    def abort(self) -> None:
        if not self._f.closed:
            self._f.close()
        self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> "RecordingWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def write_recording(path: str | Path, header: RecordingHeader, t_ns, words, **kw) -> int:
    """Write time-tagged 40-bit words as one recording; returns the number of frames."""
    counter, times, grid = frames_for_words(header, t_ns, words, **kw)
    with RecordingWriter(path, header) as wr:
        wr.write_frames(counter, times, grid)
    return int(counter.size)


class RecordingReader:
    """Stream a recording's frames in bounded memory.

    Iterating yields :class:`FrameBatch` objects (at most ``chunk_bytes`` of frames each). While
    iterating, :attr:`issues` fills with :class:`Issue` rows and :attr:`stats` with the totals;
    both are final when iteration ends. Raises only for input that cannot be read at all (no
    magic, unknown version, damaged or truncated header): everything else is an issue row.
    """

    def __init__(self, source: str | Path | BinaryIO, *, chunk_bytes: int = 8 << 20):
        if isinstance(source, (str, Path)):
            self.name = str(source)
            try:
                self._f = open(source, "rb")
            except OSError as exc:
                raise RecordingError(f"cannot open {source}: {exc.strerror}") from exc
            self._own = True
        else:
            self.name = getattr(source, "name", "<stream>")
            self._f = source
            self._own = False
        try:
            self.header = RecordingHeader.unpack_from(self._f)
        except RecordingError as exc:
            self.close()
            raise type(exc)(f"{self.name}: {exc}") from None
        self.stats = RecordingStats()
        self.stats.header_bytes = self.stats.bytes_read = len(self.header.pack())
        self.issues: list[Issue] = []
        fb = self.header.frame_bytes
        self._chunk = max(fb * 4, (chunk_bytes // fb) * fb)
        self._seen = _IntervalSet()
        self._pending_bad: list[int] = []  # offsets of CRC-failed frames since the last good frame

    def close(self) -> None:
        if self._own and not self._f.closed:
            self._f.close()

    def __enter__(self) -> "RecordingReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- frame accounting ------------------------------------------------------------------------

    def _account(self, offsets, counters, crc_ok, raw_frames) -> np.ndarray:
        """Classify frames in file order (good, duplicated, bad); infer missing from counter gaps.

        Returns the status of each frame.
        """
        st = self.stats
        status = np.zeros(counters.size, dtype=np.uint8)
        last = st.last_counter
        # fast path (the clean case): all frames check and count on from the last one
        if (
            bool(crc_ok.all())
            and (last is None or counters[0] > last)
            and (counters.size < 2 or bool(np.all(np.diff(counters) == 1)))
        ):
            self._good(int(offsets[0]), int(counters[0]))
            n = int(counters.size)
            if n > 1:
                st.frames_good += n - 1
                self._seen.add_range(int(counters[1]), int(counters[-1]))
                st.last_counter = int(counters[-1])
            return status
        fb = self.header.frame_bytes
        for j, (off, c, ok) in enumerate(zip(offsets.tolist(), counters.tolist(), crc_ok.tolist())):
            if not ok:
                status[j] = FRAME_CRC_FAILED
                st.frames_bad += 1
                self._pending_bad.append(off)
                self.issues.append(Issue(off, c, "crc", f"frame CRC-32 mismatch (counter field reads {c}, not trusted)",
                                         fb, bytes(raw_frames[j][:RAW_KEEP])))
            elif c in self._seen:
                status[j] = FRAME_DUPLICATE
                st.frames_duplicated += 1
                self.issues.append(Issue(off, c, "duplicate", f"frame {c} received again", fb))
            else:
                self._good(off, c)
        return status

    def _good(self, off: int, c: int) -> None:
        st = self.stats
        last = st.last_counter
        self._seen.add_range(c, c)
        st.frames_good += 1
        if last is None or c > last:
            # counters start at 0 (docs/FORMAT.md section 3), so a late first frame shows a gap too
            first = 0 if last is None else last + 1
            if last is None:
                st.first_counter = c
            gap = c - first
            filled = min(gap, len(self._pending_bad))
            if gap > filled:
                st.frames_missing += gap - filled
                self.issues.append(Issue(off, first, "missing",
                                         f"frames {first}..{c - 1}: {gap} expected, {filled} damaged, {gap - filled} missing"))
        else:
            # an earlier counter arriving late fills a slot counted missing before
            st.frames_missing = max(0, st.frames_missing - 1)
            self.issues.append(Issue(off, c, "out_of_order", f"frame {c} arrived after frame {last}",
                                     self.header.frame_bytes))
        if last is None or c > last:
            st.last_counter = c
        self._pending_bad.clear()

    # -- streaming -------------------------------------------------------------------------------

    def __iter__(self) -> Iterator[FrameBatch]:
        fb = self.header.frame_bytes
        slots = self.header.slots_per_frame
        buf = b""  # immutable: NumPy views into it stay valid while the next buffer is built
        base = self.stats.header_bytes  # file offset of buf[0]
        eof = False
        in_sync = True
        while True:
            if not eof and len(buf) < self._chunk + 2 * fb:
                data = self._f.read(self._chunk)
                if data:
                    buf = buf + data
                    self.stats.bytes_read += len(data)
                else:
                    eof = True
            i = 0
            batches: list[tuple[np.ndarray, ...]] = []
            while len(buf) - i >= fb:
                n = (len(buf) - i) // fb
                arr = np.frombuffer(buf, dtype=np.uint8, count=n * fb, offset=i).reshape(n, fb)
                sync_ok = (arr[:, :4].view(">u4")[:, 0] == SYNC_U32)
                k = n if sync_ok.all() else int(np.argmin(sync_ok))
                if k:
                    frames = arr[:k]
                    crc_calc = crc32_frames(np.frombuffer(buf, dtype=np.uint8), i, fb, k, 4, fb - 4)
                    crc_ok = crc_calc == frames[:, fb - 4 :].copy().view(">u4")[:, 0]
                    offsets = base + i + np.arange(k, dtype=np.int64) * fb
                    counters = frames[:, 4:8].copy().view(">u4")[:, 0].astype(np.int64)
                    times = frames[:, 8:16].copy().view(">i8")[:, 0].astype(np.int64)
                    # each 5-byte slot read as the top of a big-endian 8-byte word (strided view;
                    # the last slot's 3 extra bytes fall in the CRC, inside the frame)
                    words = np.ndarray((k, slots), dtype=">u8", buffer=buf, offset=i + 16,
                                       strides=(fb, 5)).astype(np.uint64) >> np.uint64(24)
                    status = self._account(offsets, counters, crc_ok, frames)
                    batches.append((offsets, counters, times, crc_ok, words, status))
                    self.stats.bytes_in_frames += k * fb
                    i += k * fb
                    in_sync = True
                    continue
                # expected sync missing at i: hunt for the next frame that checks
                j = self._find_frame(buf, i + 1, eof)
                if j is None:  # need more data (not at EOF): keep from i
                    break
                if in_sync:
                    self.stats.sync_losses += 1
                    in_sync = False
                self._unframed(buf, base, i, j)
                i = j
            if batches:
                yield FrameBatch(*(np.concatenate(parts) for parts in zip(*batches)))
            buf = buf[i:]
            base += i
            if eof:
                break
        if buf:
            self._tail(buf, base)
        self.close()

    def _frame_checks(self, buf: bytes, j: int) -> bool | None:
        """Does a frame that checks start at ``j``? None if the buffer is too short to tell."""
        fb = self.header.frame_bytes
        if j + fb > len(buf):
            return None
        stored = int.from_bytes(buf[j + fb - 4 : j + fb], "big")
        if zlib.crc32(memoryview(buf)[j + 4 : j + fb - 4]) == stored:
            return True
        if j + fb + 4 <= len(buf):
            return buf[j + fb : j + fb + 4] == SYNC  # damaged frame, but the next one is in step
        return None

    def _find_frame(self, buf: bytes, start: int, eof: bool) -> int | None:
        """Offset (in buf) of the next sync that begins a checking frame; len(buf) if none at EOF."""
        j = start
        while True:
            j = buf.find(SYNC, j)
            if j < 0:
                if eof:
                    return len(buf)
                # keep enough tail to catch a sync split across reads; the rest is unframed
                cut = max(start, len(buf) - (self.header.frame_bytes * 2))
                return cut if cut > start else None
            ok = self._frame_checks(buf, j)
            if ok is None:
                if eof:
                    return j  # a sync near the end: let the tail logic judge it
                return j if j > start else None
            if ok:
                return j
            j += 1

    def _unframed(self, buf: bytes, base: int, i: int, j: int) -> None:
        """Bytes buf[i:j] belong to no frame that checks: one issue row."""
        if j <= i:
            return
        n = j - i
        self.stats.bytes_unframed += n
        fb = self.header.frame_bytes
        prev = self.issues[-1] if self.issues else None
        if prev is not None and prev.kind == "garbage" and prev.offset + prev.length == base + i:
            # one stretch of garbage read across buffers stays one issue row
            total = prev.length + n
            raw = (prev.raw + bytes(buf[i : i + RAW_KEEP]))[:RAW_KEEP]
            self.issues[-1] = Issue(prev.offset, -1, "garbage",
                                    f"{total} bytes of unframed data skipped while resynchronising", total, raw)
            return
        kind = "sync_lost" if n == fb else "garbage"
        detail = (
            f"{n} bytes without a valid frame sync (one frame's length: a frame with damaged sync)"
            if n == fb else f"{n} bytes of unframed data skipped while resynchronising"
        )
        if n == fb:
            self.stats.frames_bad += 1
            self._pending_bad.append(base + i)
        self.issues.append(Issue(base + i, -1, kind, detail, n, bytes(buf[i : i + min(n, RAW_KEEP)])))

    def _tail(self, tail: bytes, offset: int) -> None:
        """Bytes after the last whole frame: a truncated frame, or garbage."""
        n = len(tail)
        if tail[:4] == SYNC[: min(4, n)]:
            self.stats.frames_truncated += 1
            self.stats.frames_bad += 1
            self._pending_bad.append(offset)
            counter = int.from_bytes(tail[4:8], "big") if n >= 8 else -1
            self.issues.append(Issue(offset, counter, "truncated",
                                     f"last frame cut short: {n} of {self.header.frame_bytes} bytes", n, tail[:RAW_KEEP]))
        else:
            self.issues.append(Issue(offset, -1, "garbage", f"{n} trailing bytes without a frame sync", n, tail[:RAW_KEEP]))
        self.stats.bytes_unframed += n

"""MCAP export of an archive's samples, plottable in Foxglove.

One channel per measurement group (``/lvdc/<group>``), protobuf messages (issue 17: about a third
of the JSON messages' bytes, built without printing a number), one message per sample of a known
quantity, in global ``log_time`` order, zstd chunks with message indexes, units and mnemonics in
channel metadata and a file Metadata record ``lvdc``. The Log (``/lvdc/log/*``) and LocationFix
(``/lvdc/ground_track``) channels, few messages, stay JSON with Foxglove's JSON schemas.

A group's schema (encoding ``protobuf``, name ``lvdc.<group>``) is a FileDescriptorSet encoded here
(:func:`_descriptor_set`, no protobuf runtime needed) of ``google/protobuf/timestamp.proto`` and
``lvdc/<group>.proto``; the fields keep the JSON messages' names (proto3)::

    google.protobuf.Timestamp timestamp = 1;   // {seconds: 120, nanos: 250000000} on the log_time epoch
    sint64 time_unix_ns = 2;                   // the true sample time, ns since 1970 UTC
    optional sint64 receipt_unix_ns = 3;       // ground receipt time, if the archive has the column
    double t_grr_s = 4;                        // 120.25
    string station = 5;                        // "BDA"
    Source source = 6;                         // enum realtime = 0, compressed = 1 (from a dump), other
    uint32 quality = 7;                        // 9
    repeated string quality_flags = 8;         // ["crc_frame", "also_received"]
    oneof quantity { double XS = 16; ... }     // the value, under the quantity's field name

The value is a oneof member, so a decoder that fills in defaults (Foxglove's) still shows only the
message's own quantity; it is written even when 0, and NaN and infinities are kept (JSON had null).

Time: ``log_time`` is the sample's time in ns since the Unix epoch. MCAP timestamps are unsigned,
and Foxglove's seconds are uint32, so neither can hold dates before 1970 (AS-203 flew in 1966):
for a mission whose GRR is before 1970 ``log_time`` is instead ns since guidance reference
release, and the Metadata record says so (``log_time_epoch = "grr"``, with ``grr_utc``).
``timestamp`` is on the same epoch as ``log_time``; ``publish_time`` is the receipt time on that
epoch when the archive has ``receipt_time``, else ``log_time``. Words the clock correction places
less than a second before GRR (estimation noise) are held at 0. A sample more than 1 s before GRR,
without a time, or past the end of Foxglove's time (2**32 s after the epoch) is left out of the
MCAP, counted (``samples_bad_time``) and returned as an issue row (kind ``mcap_time``), never the
whole file lost.

Field names are Foxglove message-path identifiers (:func:`field_names`): ``1/R`` is ``R_INV``,
``F/M`` is ``F_OVER_M``, ``T(I)`` is ``T_I``; the mnemonic and unit stay in the schema's comments
(``"XS [m]: ..."``) and in the channel metadata (``mnemonics``, ``units``).

Streaming (issue 17): every samples file is sorted by time, so the files are merged k ways in
batches (memory flat in the input size); each batch's records (samples, and the Log and LocationFix
messages of its time merged in) are built in one compiled pass over plain arrays, and cut into
chunks, compressed and CRC'd on two worker threads. A reader thread reads and prepares each
stream's batches ahead (their counts and issue rows applied in stream order), the main thread
merges, an assembler thread adds the Log and LocationFix messages and the sequence numbers in
batch order, a writer thread writes the chunks in order, past the page cache where the system
allows (``O_DIRECT``: :class:`_DirectWriter`, an I/O thread writing one staging buffer while the
other fills; elsewhere a syncer thread fdatasyncs the file as it grows). The bytes do not depend on
the threads' timing, nor on how the file is written.
"""

from __future__ import annotations

import json
import os
import queue
import re
import struct
import threading
import zlib
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

try:
    import fcntl
except ImportError:  # pragma: no cover - not on Windows (no O_DIRECT either)
    fcntl = None

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.dataset as ds
import pyarrow.parquet as pq
import zstandard
try:  # zlib's CRC-32, 5x faster (a core dependency; zlib's own where no isal wheel installs)
    from isal.isal_zlib import crc32
except ImportError:  # pragma: no cover - isal is installed with lvdc
    from zlib import crc32
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Channel, ChunkIndex, DataEnd, Footer, Header, Metadata, MetadataIndex, Schema,
                          Statistics, SummaryOffset)
from mcap.writer import MCAP0_MAGIC
from numba import njit

from lvdc import __version__
from lvdc._files import atomic_file, atomic_write_text
from lvdc._heap import keep_freed_memory, return_freed_memory
from lvdc.decoders.decode import QUALITY_FLAGS
from lvdc.errors import ArchiveError
from lvdc.telemetry.geo import MIN_POSITION_RADIUS_M, PadFrame

__all__ = ["write_mcap", "field_names", "layout_path", "check_layout_path", "FOXGLOVE_SCHEMAS", "EXTRA_TOPICS",
           "LAYOUT_PLOTS"]

S_NS = 1_000_000_000
# samples up to this long before GRR are clock-estimate noise (held at log_time 0); earlier ones are bad
EARLY_TOLERANCE_NS = S_NS
# Foxglove's Time is {sec: uint32, nsec < 1e9}: the last log_time its timestamp can hold
MAX_LOG_NS = (2**32 - 1) * S_NS + S_NS - 1
SOURCES = ("realtime", "compressed")
CHUNK_BYTES = 1 << 20  # mcap's default chunk size
# zstd "fast" level. -9 compresses the bench export's chunks in 0.82 of -4's time (about 0.2 s of
# the 10 M-word export's 3 s of CPU) to 1.25x the chunk bytes, the file 1.20x (624 -> 749 MB): the
# size issue 17's owner allowed for reaching the archive's time. -5 to -7 are slower than -4 on
# these records, -8 saves 0.13 of the time for 1.15x, -10 gives 1.36x (one thread, min of 3-4 runs)
ZSTD_LEVEL = -9
_BATCH_ROWS = 1 << 16
WORKERS = 2  # threads building and compressing batches (the machine's two cores)
# the fixed fields, and the other names in a sample message's protobuf scope (the value oneof, the
# nested enum and its values, receipt_unix_ns's synthetic oneof): no quantity field may take them
_FIXED = ("timestamp", "time_unix_ns", "receipt_unix_ns", "t_grr_s", "station", "source", "quality",
          "quality_flags", "quantity", "Source", "realtime", "compressed", "other", "_receipt_unix_ns")
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def field_names(mnemonics) -> dict[str, str]:
    """Message field name of each mnemonic: an identifier of Foxglove's message-path syntax.

    An identifier mnemonic keeps its name. Otherwise: a leading ``1/`` becomes a ``_INV`` suffix,
    ``/`` becomes ``_OVER_``, every run of other characters one ``_`` (``(M/F)I`` is
    ``M_OVER_F_I``), a leading digit gets a ``Q_`` prefix. A name that would collide with another
    mnemonic's, or with a fixed field (``timestamp``, ``quality``, ...), gets ``_2``, ``_3``, ...
    in sorted mnemonic order, so the same dictionary always gives the same names.
    """
    names = list(dict.fromkeys(mnemonics))
    out = {m: m for m in names if _IDENT.match(m) and m not in _FIXED}
    taken = set(out.values()) | set(_FIXED)
    for m in sorted(n for n in names if n not in out):
        s = m[2:] + "_INV" if m.startswith("1/") else m
        s = re.sub(r"[^A-Za-z0-9_]+", "_", s.replace("/", "_OVER_"))
        s = re.sub(r"_+", "_", s).strip("_") or "Q"
        if s[0].isdigit():
            s = "Q_" + s
        base, k = s, 1
        while s in taken:
            k += 1
            s = f"{base}_{k}"
        out[m] = s
        taken.add(s)
    return {m: out[m] for m in names}


# --- the compiled message builder -------------------------------------------------------------------
# Positions are uint64 throughout: numba checks a signed index for wraparound on every byte, which
# keeps LLVM from vectorizing the copies (the kernel ran 4x slower with int64 positions, measured in
# session 4). Mixing uint64 with an int64 gives a float in numba, hence the typed constants.
_U0, _U1, _U2, _U7, _U8, _U9, _U16 = (np.uint64(k) for k in (0, 1, 2, 7, 8, 9, 16))
_U_S = np.uint64(S_NS)
_U_7F, _U_80 = np.uint64(0x7F), np.uint64(0x80)
# protobuf wire keys (field number << 3 | wire type; 0 varint, 1 64-bit, 2 length-delimited) of
# the sample message's fixed fields (the numbers in _FIELD_NO) and of Timestamp's seconds, nanos
_K_TS, _K_TIME, _K_RECV, _K_TGRR, _K_SEC, _K_NSEC = 0x0A, 0x10, 0x18, 0x21, 0x08, 0x10
_OP_MESSAGE_INDEX = int(Opcode.MESSAGE_INDEX)  # 0x07


def _ro(a: np.ndarray) -> np.ndarray:
    """A read-only, C-contiguous view of a kernel's input: numba compiles one function per array
    type, read-only or not included, and Arrow's zero-copy arrays are read-only while a merged
    batch's are not; one type, so a fresh process compiles (or loads from its cache) the kernel
    once, not again in the middle of the export (about 0.5 s, issue 17)."""
    v = np.ascontiguousarray(a).view()
    v.flags.writeable = False
    return v


@njit(cache=True, nogil=True, error_model="numpy")
def _copy(out, p, src, a, b):
    for j in range(b - a):
        out[p + j] = src[a + j]
    return p + (b - a)


@njit(cache=True, nogil=True, error_model="numpy")
def _put_le(out, p, v, nbytes):
    u = np.uint64(v)
    for i in range(nbytes):
        out[p + np.uint64(i)] = np.uint8(u & np.uint64(0xFF))
        u >>= _U8


@njit(cache=True, nogil=True, error_model="numpy")
def _put_varint(out, p, u):
    """Base-128 varint of the unsigned ``u`` (protobuf encoding guide, "Base 128 Varints")."""
    while u >= _U_80:
        out[p] = np.uint8((u & _U_7F) | _U_80)
        u >>= _U7
        p += _U1
    out[p] = np.uint8(u)
    return p + _U1


@njit(cache=True, nogil=True, error_model="numpy")
def _zigzag(v):
    """sint64's ZigZag mapping: 0, -1, 1, -2 ... to 0, 1, 2, 3 ... (the sign moved to bit 0)."""
    return np.uint64(v << 1) ^ np.uint64(v >> 63)


@njit(cache=True, nogil=True, error_model="numpy")
def _header(out, p, chan, seq, lg, pub):
    """A Message record's fixed part (opcode, [length], channel, sequence, log and publish time)."""
    out[p] = 0x05
    _put_le(out, p + np.uint64(9), chan, 2)
    _put_le(out, p + np.uint64(11), seq & 0xFFFFFFFF, 4)  # u32 in MCAP: counted on, wrapping
    _put_le(out, p + np.uint64(15), lg, 8)
    _put_le(out, p + np.uint64(23), pub, 8)
    return p + np.uint64(31)


@njit(cache=True, nogil=True, error_model="numpy")
def _build(t, recv, has_r, chan, tail, val_bits, et, echan, epos, xpay, xoff, seq, base_ns, grr_ns, max_log,
           tgrr_exact, frag, foff, out, rec_off, log, mchan):
    """MCAP Message records (opcode, length, channel, sequence, log/publish time, payload) into
    ``out``: the samples (``t`` ...) and, merged in, the extra messages (``et`` ...), extra j
    before sample ``epos[j]`` (so after the samples of its time).

    A record's ``log`` is its time on the log_time epoch (``t - base_ns``, held in 0 ..
    ``max_log``); a sample's publish time is its receipt time on that epoch where ``has_r`` and it
    fits, else ``log``; ``seq`` holds each channel's next sequence number and is counted on. A
    sample's protobuf message, fields in number order as protobuf serializes them, zero scalars
    left out (proto3): ``timestamp`` (seconds, nanos of ``log``), ``time_unix_ns`` (``t``, sint64),
    ``receipt_unix_ns`` (where ``has_r``), ``t_grr_s`` (``(t - grr_ns) / 1e9``, or
    ``tgrr_exact[i]`` if that is not empty), then ``frag[foff[tail[i]]:foff[tail[i] + 1]]``
    (station, source, quality, quality_flags and the value field's key, one fragment per station,
    source, quality and quantity) and the value's 8 bytes (``val_bits``). An extra's payload is
    ready: ``xpay[xoff[j]:xoff[j + 1]]`` (a Log or LocationFix, JSON). Returns the bytes written;
    record k starts at ``rec_off[k]``, its log time is ``log[k]`` and its channel ``mchan[k]``.
    """
    p = _U0
    n = t.size
    m = et.size
    exact = tgrr_exact.size > 0
    f64 = np.empty(1, np.float64)  # a double's bits, through a view (numba has no scalar bit cast)
    f64_bits = f64.view(np.uint64)
    j = 0
    k = 0
    for i in range(n + 1):
        while j < m and (i == n or epos[j] <= i):  # the extras that go before sample i
            c = echan[j]
            lg = min(max(et[j] - base_ns, 0), max_log)
            rec_off[k], log[k], mchan[k] = p, lg, c
            q = _header(out, p, c, seq[c], lg, lg)
            seq[c] += 1
            q = _copy(out, q, xpay, xoff[j], xoff[j + 1])
            _put_le(out, p + _U1, q - p - _U9, 8)
            p = q
            j += 1
            k += 1
        if i == n:
            break
        c = chan[i]
        lg = min(max(t[i] - base_ns, 0), max_log)
        pub = lg
        if has_r[i] and recv[i] >= base_ns and recv[i] <= base_ns + max_log:
            pub = recv[i] - base_ns
        rec_off[k], log[k], mchan[k] = p, lg, c
        q = _header(out, p, c, seq[c], lg, pub)
        seq[c] += 1
        k += 1
        out[q] = _K_TS
        ln = q + _U1  # the Timestamp's length: at most 12 bytes, one byte
        q += _U2
        ul = np.uint64(lg)
        s = ul // _U_S
        if s != _U0:
            out[q] = _K_SEC
            q = _put_varint(out, q + _U1, s)
        ns = ul - s * _U_S
        if ns != _U0:
            out[q] = _K_NSEC
            q = _put_varint(out, q + _U1, ns)
        out[ln] = np.uint8(q - ln - _U1)
        if t[i] != 0:
            out[q] = _K_TIME
            q = _put_varint(out, q + _U1, _zigzag(t[i]))
        if has_r[i]:  # proto3 optional: present whenever the archive has the time, 0 included
            out[q] = _K_RECV
            q = _put_varint(out, q + _U1, _zigzag(recv[i]))
        tg = tgrr_exact[i] if exact else np.float64(t[i] - grr_ns) / 1e9
        if tg != 0.0:
            out[q] = _K_TGRR
            f64[0] = tg
            _put_le(out, q + _U1, f64_bits[0], 8)
            q += _U9
        kk = tail[i]
        q = _copy(out, q, frag, foff[kk], foff[kk + 1])
        _put_le(out, q, val_bits[i], 8)  # a oneof member: written even when 0 (NaN and inf kept)
        q += _U8
        _put_le(out, p + _U1, q - p - _U9, 8)  # record length: everything after opcode and length
        p = q
    rec_off[k] = p
    return p


@njit(cache=True, nogil=True, error_model="numpy")
def _message_indexes(chan, log, rec_off, a, e, n_chan):
    """The MessageIndex records of records a..e (one chunk), ready to write: one record a channel
    that has messages there, in channel order (MCAP spec: opcode 0x07, length, channel id, the
    entries' byte length, then (log_time, offset in the chunk) pairs, u64 each, in time order).
    Built here in one pass over the records (issue 17: the per-channel ``struct.pack`` and the
    joins of the entries' bytes were a tenth of the writer's and workers' time). Returns the bytes,
    the channels and each channel's record's offset in the bytes."""
    counts = np.zeros(n_chan, np.int64)
    for i in range(a, e):
        counts[chan[i]] += 1
    n_rec = 0
    for c in range(n_chan):
        if counts[c]:
            n_rec += 1
    out = np.empty(15 * n_rec + 16 * (e - a), np.uint8)
    chans = np.empty(n_rec, np.int64)
    rel = np.empty(n_rec, np.int64)
    nxt = np.zeros(n_chan, np.uint64)  # where each channel's next entry goes (uint64: see above)
    pos = _U0
    k = 0
    for c in range(n_chan):
        m = np.uint64(counts[c])
        if m:
            chans[k], rel[k] = c, pos
            out[pos] = _OP_MESSAGE_INDEX
            _put_le(out, pos + _U1, np.uint64(6) + _U16 * m, 8)  # channel id 2 + byte length 4 + entries
            _put_le(out, pos + _U9, c, 2)
            _put_le(out, pos + np.uint64(11), _U16 * m, 4)
            nxt[c] = pos + np.uint64(15)
            pos += np.uint64(15) + _U16 * m
            k += 1
    base = rec_off[a]
    for i in range(a, e):
        c = chan[i]
        q = nxt[c]
        _put_le(out, q, log[i], 8)
        _put_le(out, q + _U8, rec_off[i] - base, 8)
        nxt[c] = q + _U16
    return out, chans, rel


# --- the protobuf schema: a FileDescriptorSet, itself protobuf, encoded here -----------------------
# (google/protobuf/descriptor.proto; no protobuf runtime needed to write it, the tests parse it
# with the protobuf package and protobufjs). Field numbers of the messages used:
# FileDescriptorSet.file 1; FileDescriptorProto name 1, package 2, dependency 3, message_type 4,
# source_code_info 9, syntax 12; DescriptorProto name 1, field 2, enum_type 4, oneof_decl 8;
# FieldDescriptorProto name 1, number 3, label 4, type 5, type_name 6, oneof_index 9, json_name 10,
# proto3_optional 17; OneofDescriptorProto name 1; EnumDescriptorProto name 1, value 2;
# EnumValueDescriptorProto name 1, number 2; SourceCodeInfo location 1; Location path 1, span 2,
# leading_comments 3.
_LABEL_OPTIONAL, _LABEL_REPEATED = 1, 3
_T_DOUBLE, _T_STRING, _T_MESSAGE, _T_UINT32, _T_ENUM, _T_SINT64 = 1, 9, 11, 13, 14, 18
# the sample message's fixed fields: name -> (number, type, label, type name, comment)
_FIELD_NO = {"timestamp": 1, "time_unix_ns": 2, "receipt_unix_ns": 3, "t_grr_s": 4, "station": 5, "source": 6,
             "quality": 7, "quality_flags": 8}
VALUE_FIELD_BASE = 16  # the quantities' fields: 16, 17, ... in dictionary order (two-byte keys)
SOURCE_OTHER = "other"  # a source name the archive's schema does not define (realtime, compressed)
TIMESTAMP_PROTO = "google/protobuf/timestamp.proto"


def _pb_varint(u: int) -> bytes:
    out = bytearray()
    while u >= 0x80:
        out.append(u & 0x7F | 0x80)
        u >>= 7
    out.append(u)
    return bytes(out)


def _pb_key(number: int, wire: int) -> bytes:
    return _pb_varint(number << 3 | wire)


def _pb_int(number: int, v: int) -> bytes:
    return _pb_key(number, 0) + _pb_varint(v)


def _pb_bytes(number: int, data: bytes | str) -> bytes:
    data = data.encode() if isinstance(data, str) else data
    return _pb_key(number, 2) + _pb_varint(len(data)) + data


def _pb_field(name: str, number: int, type_: int, *, label: int = _LABEL_OPTIONAL, type_name: str = "",
              oneof: int | None = None, proto3_optional: bool = False) -> bytes:
    b = _pb_bytes(1, name) + _pb_int(3, number) + _pb_int(4, label) + _pb_int(5, type_)
    if type_name:
        b += _pb_bytes(6, type_name)
    if oneof is not None:
        b += _pb_int(9, oneof)
    b += _pb_bytes(10, name)  # json_name: the field's own name (no camelCase clashes between mnemonics)
    if proto3_optional:
        b += _pb_int(17, 1)
    return b


def _pb_enum(name: str, values) -> bytes:
    return _pb_bytes(1, name) + b"".join(_pb_bytes(2, _pb_bytes(1, v) + _pb_int(2, k)) for k, v in enumerate(values))


def _pb_file(name: str, package: str, messages: list[bytes], *, deps=(), comments=()) -> bytes:
    b = _pb_bytes(1, name) + _pb_bytes(2, package) + b"".join(_pb_bytes(3, d) for d in deps)
    b += b"".join(_pb_bytes(4, m) for m in messages)
    if comments:  # SourceCodeInfo: a comment on each (path) of the file, as protoc keeps them
        locs = [_pb_bytes(1, b"".join(_pb_varint(k) for k in path)) + _pb_bytes(2, b"\x00\x00\x00")
                + _pb_bytes(3, " " + text + "\n") for path, text in comments]
        b += _pb_bytes(9, b"".join(_pb_bytes(1, loc) for loc in locs))
    return b + _pb_bytes(12, "proto3")


# google/protobuf/timestamp.proto's Timestamp, the well-known type Foxglove reads as a time
_TIMESTAMP_FILE = _pb_file(TIMESTAMP_PROTO, "google.protobuf", [
    _pb_bytes(1, "Timestamp") + _pb_bytes(2, _pb_field("seconds", 1, 3)) + _pb_bytes(2, _pb_field("nanos", 2, 5))])


def message_name(groups) -> dict[str, str]:
    """Protobuf message name of each group (``lvdc.<name>``): :func:`field_names`' identifiers."""
    return field_names(groups)


def _descriptor_set(msg: str, rows: list[dict], fields: dict, has_recv: bool) -> bytes:
    """The FileDescriptorSet of group message ``lvdc.<msg>`` (MCAP schema encoding ``protobuf``).

    ``syntax = "proto3"``; in ``.proto`` terms::

        message <msg> {
          enum Source { realtime = 0; compressed = 1; other = 2; }
          google.protobuf.Timestamp timestamp = 1;   // on the log_time epoch
          sint64 time_unix_ns = 2;
          optional sint64 receipt_unix_ns = 3;       // only if the archive has receipt_time
          double t_grr_s = 4;
          string station = 5;
          Source source = 6;
          uint32 quality = 7;
          repeated string quality_flags = 8;
          oneof quantity { double XS = 16; double YS = 17; ... }   // the group's quantities
        }
    """
    qual = ", ".join(f"{v}={k}" for k, v in QUALITY_FLAGS.items())
    fixed = [
        ("timestamp", _T_MESSAGE, {"type_name": ".google.protobuf.Timestamp"},
         "sample time on the log_time epoch (the lvdc metadata record's log_time_epoch: unix, or grr for a "
         "mission before 1970)"),
        ("time_unix_ns", _T_SINT64, {}, "sample time, ns since 1970-01-01 UTC (negative before)"),
        ("receipt_unix_ns", _T_SINT64, {"oneof": 1, "proto3_optional": True},
         "ground receipt time, ns since 1970-01-01 UTC (absent: not known)"),
        ("t_grr_s", _T_DOUBLE, {}, "mission time from guidance reference release [s]"),
        ("station", _T_STRING, {}, "ground station that received the word"),
        ("source", _T_ENUM, {"type_name": f".lvdc.{msg}.Source"},
         "realtime: telemetered as taken; compressed: reconstructed (lossy) from a compression dump"),
        ("quality", _T_UINT32, {}, f"bit flags: {qual}"),
        ("quality_flags", _T_STRING, {"label": _LABEL_REPEATED}, "names of the quality bits set"),
    ]
    if not has_recv:
        fixed = [f for f in fixed if f[0] != "receipt_unix_ns"]
    parts, comments = [], []
    for k, (name, type_, kw, doc) in enumerate(fixed):
        parts.append(_pb_bytes(2, _pb_field(name, _FIELD_NO[name], type_, **kw)))
        comments.append(([4, 0, 2, k], doc))
    for j, r in enumerate(rows):
        doc = f"{r['name']} [{r['unit']}]" + (f": {r['description']}" if r.get("description") else "")
        parts.append(_pb_bytes(2, _pb_field(fields[r["name"]], VALUE_FIELD_BASE + j, _T_DOUBLE, oneof=0)))
        comments.append(([4, 0, 2, len(fixed) + j], doc))
    body = (_pb_bytes(1, msg) + b"".join(parts) + _pb_bytes(4, _pb_enum("Source", SOURCES + (SOURCE_OTHER,)))
            + _pb_bytes(8, _pb_bytes(1, "quantity")))  # oneof 0: the one quantity a message carries
    if has_recv:  # proto3 optional is a synthetic oneof, after the real ones
        body += _pb_bytes(8, _pb_bytes(1, "_receipt_unix_ns"))
    comments.insert(0, ([4, 0], f"lvdc.{msg}: one sample of a quantity of this measurement group"))
    lvdc_file = _pb_file(f"lvdc/{msg}.proto", "lvdc", [body], deps=[TIMESTAMP_PROTO], comments=comments)
    return _pb_bytes(1, _TIMESTAMP_FILE) + _pb_bytes(1, lvdc_file)


# --- reading the samples in time order --------------------------------------------------------------

_ISSUE_COLUMNS = ("pass_id", "frame", "byte_offset")  # read only for a batch with a bad time


class _Stream:
    """One samples file as a stream of prepared batches (good rows only), in time order."""

    def __init__(self, path: Path, station: str, ex: "_Export", batch_rows: int):
        self.path, self.station, self.ex = path, station, ex
        # read page by page, not a whole column chunk at once: ten passes open together held about
        # 50 MB more (issue 17, measured on the 10 M-word bench archive)
        pf = pq.ParquetFile(path, pre_buffer=False, buffer_size=1 << 20)
        names = pf.schema_arrow.names
        self.has_receipt = "receipt_time" in names
        cols = [c for c in ("time", "name", "value", "quality", "source", "pass_id", "frame", "byte_offset",
                            "receipt_time", "station") if c in names]
        missing = {"time", "name", "value"} - set(cols)
        if missing:
            raise ArchiveError(f"{path}: samples file has no column {', '.join(sorted(missing))} "
                               f"(expected the archive's samples schema: time, name, value, ...)")
        md = pf.metadata
        declared = md.num_row_groups > 0 and all(
            (sc := md.row_group(i).sorting_columns) and sc[0].column_index == names.index("time")
            and not sc[0].descending for i in range(md.num_row_groups))
        self.pf, self.lazy, self._group = pf, [], None
        self._luts: dict = {}
        self.batch_start = self._row = 0  # the file row of the batch's first row, and of the next's
        if declared or self._sorted(pf, batch_rows):
            # the columns only an issue row needs are read when a batch has one (_column): they
            # were 40 % of the reading CPU; Arrow's thread pool is off (the workers fill the cores)
            self.lazy = [c for c in _ISSUE_COLUMNS if c in cols]
            self._it = pf.iter_batches(batch_size=batch_rows, columns=[c for c in cols if c not in self.lazy],
                                       use_threads=False)
        else:  # not sorted by time (not one the archive writes): a pass fits in memory, sort it
            table = pf.read(columns=cols).sort_by("time")
            self._it = iter(table.to_batches(max_chunksize=batch_rows))
        self._last_t = None
        self._ahead = None  # the read-ahead batch (a future on ex.reader)
        self.exhausted = False

    def lut(self, key: str, col, lut_of: dict) -> tuple[np.ndarray, np.ndarray]:
        """:func:`_codes` of a column, its lut kept while the batches' dictionary stays the same
        (a Parquet column chunk's: the same for every batch of a row group)."""
        if not pa.types.is_dictionary(col.type):
            return _codes(col, lut_of)
        d = col.dictionary
        kept = self._luts.get(key)
        if kept is None or not (kept[0] is d or kept[0].equals(d)):
            kept = self._luts[key] = (d, np.array([lut_of.get(v, -1) for v in d.to_pylist()] + [-1], np.int64))
        return _filled(col.indices, len(d)).to_numpy(zero_copy_only=False), kept[1]

    def column(self, b: pa.RecordBatch, name: str):
        """Column ``name`` of batch ``b`` (None if the file has none): from the batch, or for a lazy
        one read from the batch's row groups (the last group read is kept: bad rows come in runs)."""
        if name in b.schema.names:
            return b.column(name)
        if name not in self.lazy:
            return None
        parts, pos, start, end = [], 0, self.batch_start, self.batch_start + b.num_rows
        md = self.pf.metadata
        for i in range(md.num_row_groups):
            k = md.row_group(i).num_rows
            if pos < end and pos + k > start:
                if self._group is None or self._group[0] != i:
                    self._group = (i, self.pf.read_row_group(i, columns=self.lazy))
                a = max(start - pos, 0)
                parts.append(self._group[1].column(name).slice(a, min(end - pos, k) - a))
            pos += k
        return pa.chunked_array([c for p in parts for c in p.chunks], parts[0].type).combine_chunks()

    @staticmethod
    def _sorted(pf, batch_rows) -> bool:
        last = None
        for b in pf.iter_batches(batch_size=batch_rows, columns=["time"]):
            t = b.column(0).cast(pa.int64()).to_numpy(zero_copy_only=False)
            if t.size and ((last is not None and t[0] < last) or np.any(t[1:] < t[:-1])):
                return False
            last = t[-1] if t.size else last
        return True

    def _read(self):
        return next(self._it, None)

    def _read_prepared(self):
        """The next non-empty prepared batch (or None at the end) and the side effects of the
        batches read for it (counts, issue rows), which the main thread applies in stream order
        (:meth:`_Export.apply`): this runs on the reader thread, and the issue rows' order and
        merging must not depend on how far it has read ahead."""
        effects = []
        while True:
            b = self._read()
            if b is None:
                return None, effects
            self.batch_start, self._row = self._row, self._row + b.num_rows
            r = self.ex.prepare(b, self, effects)
            if r is not None:
                return r, effects

    def prefetch(self, executor) -> None:
        """Start reading the first batch on ``executor`` (the merge needs every stream's first
        batch: all of them queued before any second one, shared by the reader and the worker
        pool, idle until the first merge; issue 17). The batches after it are read in turn."""
        if executor is not None and self._ahead is None and not self.exhausted:
            self._ahead = executor.submit(self._read_prepared)

    def next(self):
        """The next non-empty prepared batch, or None at the end. With the export's reader thread
        (``ex.reader``) the batch after it is read and prepared meanwhile (Parquet decoding, casts,
        codes, tails: issue 17, the main thread only merges), one batch ahead a stream."""
        reader = self.ex.reader
        if reader is None:
            r, effects = self._read_prepared()
        else:
            r, effects = (self._ahead or reader.submit(self._read_prepared)).result()
            self._ahead = reader.submit(self._read_prepared) if r is not None else None
        self.ex.apply(effects)
        if r is None:
            self.exhausted = True
        return r


def _filled(col, fill):
    """``col`` with its nulls set to ``fill`` (not copied when it has none: most columns)."""
    return col if col.null_count == 0 else col.fill_null(fill)


def _codes(col, lut_of: dict) -> tuple[np.ndarray, np.ndarray]:
    """A (dictionary) string column as (indices, lut): ``lut[indices]`` are the values' codes
    through ``lut_of`` (value -> code, -1 unknown and null)."""
    if not pa.types.is_dictionary(col.type):
        col = pc.dictionary_encode(col)
    lut = np.array([lut_of.get(v, -1) for v in col.dictionary.to_pylist()] + [-1], np.int64)
    return _filled(col.indices, len(col.dictionary)).to_numpy(zero_copy_only=False), lut


@njit(cache=True, nogil=True, error_model="numpy")
def _prep(t, name_idx, name_lut, src_idx, ctx_lut, q, v, r, r_valid, lo, hi, chan_of_name, tail_lut, nc,
          o_t, o_code, o_ctx, o_q, o_v, o_chan, o_tail, o_r, o_rnull, counts):
    """A read batch's good rows (a known quantity, a time in ``lo`` .. ``hi``) in one pass, into
    the ``o_*`` arrays: code, context (station and source), channel and tail (-1: not made yet)
    looked up; ``counts`` gets the unknown names, the bad times of known ones, the tails missing,
    and whether a row was left out. Until one is, the rows' time, quality, value and receipt time
    are not copied (``counts[3]`` 0: the batch's own arrays are the kept rows'; issue 17: most
    batches keep every row, and the copies were a third of the pass). Returns the rows kept."""
    k = 0
    unknown = 0
    bad = 0
    miss = 0
    packed = False
    n_lut = tail_lut.size
    for i in range(t.size):
        c = name_lut[name_idx[i]]
        ti = t[i]
        if c < 0 or ti < lo or ti > hi:
            if c < 0:
                unknown += 1
            else:
                bad += 1
            if not packed:  # the first row left out: the rows before it, copied now (k == i)
                packed = True
                for j in range(k):
                    o_t[j], o_q[j], o_v[j], o_r[j] = t[j], q[j], v[j], r[j]
            continue
        cx = ctx_lut[src_idx[i]]
        qq = np.int64(q[i])
        key = (cx * 256 + qq) * nc + c
        tl = tail_lut[key] if key < n_lut else -1
        if tl < 0:
            miss += 1
        if packed:
            o_t[k], o_q[k], o_v[k], o_r[k] = ti, q[i], v[i], r[i]
        o_code[k], o_ctx[k], o_chan[k], o_tail[k], o_rnull[k] = c, cx, chan_of_name[c], tl, not r_valid[i]
        k += 1
    counts[3] = packed
    counts[0], counts[1], counts[2] = unknown, bad, miss
    return k


class _Export:
    def __init__(self, manifest: dict, dict_rows: list[dict], batch_rows: int):
        self.grr_ns = int(manifest["grr_utc_ns"])
        self.epoch = "grr" if self.grr_ns < 0 else "unix"
        self.base_ns = self.grr_ns if self.epoch == "grr" else 0
        self.batch_rows = batch_rows
        self.listed = [f for f in manifest.get("files", []) if isinstance(f, str)]
        self.passes = [p for p in manifest.get("passes", []) if isinstance(p, dict)]
        self.file_of = {p["pass_id"]: p["file"] for p in self.passes if "pass_id" in p and "file" in p}
        rows = list(dict_rows)
        self.groups = sorted({r["group"] for r in rows})
        gi = {g: k for k, g in enumerate(self.groups)}
        self.fields = field_names([r["name"] for r in rows])
        self.name_code = {r["name"]: k for k, r in enumerate(rows)}
        self.chan_of_name = np.array([gi[r["group"]] + 1 for r in rows], np.int64)  # channel ids from 1
        self.rows = rows
        self.ctx_of: dict[tuple, int] = {}
        self.ctx_frags: list[bytes] = []
        self.bad = 0
        self.unknown = 0
        self.issues: list[dict] = []
        self.messages = message_name(self.groups)  # group -> protobuf message name (lvdc.<name>)
        # each quantity's field number in its group's message: 16, 17, ... in dictionary order
        pos_in_group = {g: 0 for g in self.groups}
        self.value_no = []
        for r in rows:
            self.value_no.append(VALUE_FIELD_BASE + pos_in_group[r["group"]])
            pos_in_group[r["group"]] += 1
        self._field_frags = [_pb_key(no, 1) for no in self.value_no]  # the double's key
        self._qual_frags = [(_pb_int(_FIELD_NO["quality"], q) if q else b"")
                            + b"".join(_pb_bytes(_FIELD_NO["quality_flags"], k)
                                       for k, bit in QUALITY_FLAGS.items() if q & bit) for q in range(256)]
        # one tail per (station and source, quality, quantity) seen
        self._frags: list[bytes] = []
        self._tail_lut = np.full(0, -1, np.int64)
        self._pool = None
        self._lock = threading.Lock()  # the tails and their fragment pool
        self._free: queue.SimpleQueue = queue.SimpleQueue()  # output buffers the workers hand back
        self.reader = None  # the thread that reads the samples files ahead (write_mcap sets it)
        self.first_pool = None  # where half the streams' first batches are read (write_mcap: the workers)

    def pool(self):
        """(fragment bytes, fragment offsets): a snapshot, rebuilt only when a tail was added."""
        with self._lock:
            return self._snapshot()

    def _snapshot(self):
        if self._pool is None:
            lens = np.array([len(f) for f in self._frags], np.uint64)
            foff = np.zeros(lens.size + 1, np.uint64)
            np.cumsum(lens, out=foff[1:])
            self._pool = (np.frombuffer(b"".join(self._frags), np.uint8), foff, int(lens.max(initial=0)))
        return self._pool

    def ctx(self, station: str, source: str) -> int:
        with self._lock:  # streams' first batches are prepared on two threads
            return self._ctx(station, source)

    def _ctx(self, station: str, source: str) -> int:
        key = (station, source)
        if key not in self.ctx_of:
            self.ctx_of[key] = len(self.ctx_frags)
            # proto3 leaves out the enum's zero (realtime); a name the schema lacks is "other"
            code = SOURCES.index(source) if source in SOURCES else len(SOURCES)
            self.ctx_frags.append(_pb_bytes(_FIELD_NO["station"], station.encode("utf-8", "backslashreplace"))
                                  + (_pb_int(_FIELD_NO["source"], code) if code else b""))
        return self.ctx_of[key]

    def tails(self, ctx: np.ndarray, q: np.ndarray, code: np.ndarray) -> np.ndarray:
        """Each row's tail fragment (station, source, quality and flags, the value's key), made once
        (on the reader thread, while the main thread may take a :meth:`pool` snapshot: locked)."""
        with self._lock:
            return self._tails(ctx, q, code)

    def _grow_tail_lut(self):
        need = len(self.ctx_frags) * 256 * len(self.rows)
        if self._tail_lut.size < need:
            lut = np.full(need, -1, np.int64)
            lut[:self._tail_lut.size] = self._tail_lut
            self._tail_lut = lut

    def _tails(self, ctx, q, code):
        nc = len(self.rows)
        key = (ctx.astype(np.int64) * 256 + q) * nc + code
        self._grow_tail_lut()
        idx = self._tail_lut[key]
        miss = idx < 0
        if miss.any():
            for k in np.unique(key[miss]).tolist():
                rest, c = divmod(k, nc)
                cx, qq = divmod(rest, 256)
                self._tail_lut[k] = len(self._frags)
                self._frags.append(self.ctx_frags[cx] + self._qual_frags[qq] + self._field_frags[c])
            self._pool = None
            idx = self._tail_lut[key]
        return idx

    def prepare(self, b: pa.RecordBatch, st: _Stream, effects: list):
        """A read batch's good rows as plain arrays, with their channels and tails; the counts and
        issue rows go to ``effects`` (see :meth:`apply`)."""
        n = b.num_rows
        if not n:
            return None
        tcol = b.column("time").cast(pa.int64())
        t = _filled(tcol, np.iinfo(np.int64).min).to_numpy(zero_copy_only=False)
        name_idx, name_lut = st.lut("name", b.column("name"), self.name_code)
        # bad times: none, more than 1 s before GRR, or past the last Foxglove timestamp
        lo, hi = self.grr_ns - EARLY_TOLERANCE_NS, self.base_ns + MAX_LOG_NS
        if "source" in b.schema.names:
            src = b.column("source")
            if not pa.types.is_dictionary(src.type):
                src = pc.dictionary_encode(src)
            sdict = [s if s is not None else "realtime" for s in src.dictionary.to_pylist()]
            src_idx = _filled(src.indices, len(sdict)).to_numpy(zero_copy_only=False)
        else:
            sdict, src_idx = ["realtime"], np.zeros(n, np.int32)
        station = self.station_of(b, st)
        ctx_lut = np.array([self.ctx(station, s) for s in sdict] + [self.ctx(station, "realtime")], np.int64)
        q = (_filled(b.column("quality").cast(pa.uint8()), 0).to_numpy(zero_copy_only=False)
             if "quality" in b.schema.names else np.zeros(n, np.uint8))
        v = _filled(b.column("value").cast(pa.float64()), np.nan).to_numpy(zero_copy_only=False)
        if st.has_receipt:
            rc = b.column("receipt_time").cast(pa.int64())
            r_valid = rc.is_valid().to_numpy(zero_copy_only=False)
            r = _filled(rc, 0).to_numpy(zero_copy_only=False)
        else:
            r_valid, r = np.zeros(n, bool), np.zeros(n, np.int64)
        nc = len(self.rows)
        with self._lock:
            self._grow_tail_lut()
            tail_lut = self._tail_lut
        o = {"t": np.empty(n, np.int64), "code": np.empty(n, np.int64), "ctx": np.empty(n, np.int64),
             "q": np.empty(n, np.uint8), "v": np.empty(n, np.float64), "chan": np.empty(n, np.int64),
             "tail": np.empty(n, np.int64), "r": np.empty(n, np.int64), "r_null": np.empty(n, bool)}
        counts = np.zeros(4, np.int64)
        m = _prep(_ro(t), _ro(name_idx), _ro(name_lut), _ro(src_idx), _ro(ctx_lut), _ro(q), _ro(v), _ro(r),
                  _ro(r_valid), lo, hi, _ro(self.chan_of_name), _ro(tail_lut), nc, o["t"], o["code"], o["ctx"],
                  o["q"], o["v"], o["chan"], o["tail"], o["r"], o["r_null"], counts)
        unknown, n_bad, miss = (int(c) for c in counts[:3])
        effects.append(("unknown", unknown))
        if n_bad:
            code = name_lut[name_idx]
            self._issues(b, st, t, (code >= 0) & ~((t >= lo) & (t <= hi)), lo, effects)
        if not m:
            return None
        if not counts[3]:  # every row kept: their own arrays
            o["t"], o["q"], o["v"], o["r"] = t, q, v, r
        out = {k: a[:m] for k, a in o.items()}
        if not st.has_receipt:
            del out["r"], out["r_null"]
        if miss:  # tails not seen before: made here, the rows looked up again
            out["tail"] = self.tails(out["ctx"], out["q"], out["code"])
        return out

    def station_of(self, b, st) -> str:
        if st.station or "station" not in b.schema.names:
            return st.station
        return str(b.column("station")[0])

    def apply(self, effects: list) -> None:
        """The counts and issue rows of prepared batches (:meth:`prepare`), in the order read: an
        issue row continues the last one when it is the same frame (a frame cut by a batch)."""
        for kind, v in effects:
            if kind == "unknown":
                self.unknown += v
            elif kind == "bad":
                self.bad += v
            else:
                last = self.issues[-1] if self.issues else None
                if last is not None and last["_key"] == v["_key"]:
                    last["_n"] += v["_n"]  # the same frame continued from the previous batch
                    last["detail"] = last["_detail"].format(n=last["_n"])
                else:
                    self.issues.append(v)

    def _issues(self, b, st, t, bad, lo, effects):
        """Issue rows for the bad-time samples of a batch: one per frame (run of equal frames)."""
        n = b.num_rows
        idx = np.flatnonzero(bad)
        effects.append(("bad", int(idx.size)))

        def col(name, fill):
            c = st.column(b, name)
            if c is None:
                return np.full(n, fill, np.int64)
            return c.cast(pa.int64()).fill_null(fill).to_numpy(zero_copy_only=False)

        frame, off = col("frame", -1)[idx], col("byte_offset", -1)[idx]
        ts = t[idx]
        pid_col = st.column(b, "pass_id")
        pass_ids = (pid_col.take(pa.array(idx)).cast(pa.string()).to_pylist() if pid_col is not None
                    else [""] * idx.size)
        reason = np.where(ts == np.iinfo(np.int64).min, 0, np.where(ts < lo, 1, 2))
        start = np.ones(idx.size, bool)
        start[1:] = (frame[1:] != frame[:-1]) | (reason[1:] != reason[:-1]) | (np.diff(idx) != 1)
        bounds = np.append(np.flatnonzero(start), idx.size)
        station = self.station_of(b, st)
        for a, e in zip(bounds[:-1], bounds[1:]):
            pid = pass_ids[a] or ""
            r = int(reason[a])
            if r == 0:
                why = "has no time"
            elif r == 1:
                why = (f"is {(self.grr_ns - int(ts[a])) / 1e9:.3f} s before guidance reference release "
                       f"(more than the {EARLY_TOLERANCE_NS / 1e9:g} s clock noise the MCAP holds at GRR)")
            else:
                why = (f"is {(int(ts[a]) - self.base_ns) / 1e9 / 86400 / 365.25:.0f} years after the log_time "
                       "epoch, past the last time a Foxglove timestamp (uint32 seconds) can hold")
            cnt = int(e - a)
            when = "" if r == 0 else f" (time {np.datetime64(int(ts[a]), 'ns')}Z)"
            detail = f"{{n}} sample(s) of frame {int(frame[a])}: time{when} {why}; left out of the MCAP"
            effects.append(("issue", {"file": self.file_of.get(pid, str(st.path)), "station": station,
                                      "pass_id": pid, "offset": int(off[a]), "frame": int(frame[a]),
                                      "kind": "mcap_time", "detail": detail.format(n=cnt), "length": 0, "raw": b"",
                                      "_key": (str(st.path), pid, int(frame[a]), r), "_n": cnt, "_detail": detail}))

    def merged(self, streams: list[_Stream]):
        """Batches of good rows from all streams in global time order (k-way merge by batches)."""
        for k, s in enumerate(streams):
            s.prefetch(self.reader if k % 2 == 0 or self.first_pool is None else self.first_pool)
        buf = [s.next() for s in streams]
        pend, pend_n = [], 0
        while True:
            live = [i for i, x in enumerate(buf) if x is not None]
            if not live:
                break
            # rows up to the earliest buffered tail of a stream that has more to come are final
            tails = [buf[i]["t"][-1] for i in live if not streams[i].exhausted]
            horizon = min(tails) if tails else None
            parts = []
            for i in live:
                x = buf[i]
                m = x["t"].size if horizon is None else int(np.searchsorted(x["t"], horizon, side="right"))
                if m == 0:
                    continue
                parts.append({k: v[:m] for k, v in x.items()})
                if m == x["t"].size:
                    buf[i] = streams[i].next()
                else:
                    buf[i] = {k: v[m:] for k, v in x.items()}
            pend.append(parts)
            pend_n += sum(p["t"].size for p in parts)
            if pend_n >= self.batch_rows:
                yield self._concat(pend)
                pend, pend_n = [], 0
        if pend_n:
            yield self._concat(pend)

    def _concat(self, pend):
        out = []
        for parts in pend:  # each round's parts interleave in time; rounds follow each other
            if len(parts) == 1:
                out.append(parts[0])
                continue
            cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0] if all(k in p for p in parts)}
            if any("r" in p for p in parts) and "r" not in cat:
                cat["r"] = np.concatenate([p.get("r", np.zeros(p["t"].size, np.int64)) for p in parts])
                cat["r_null"] = np.concatenate([p.get("r_null", np.ones(p["t"].size, bool)) for p in parts])
            order = np.argsort(cat["t"], kind="stable")  # ties: file order
            out.append({k: v[order] for k, v in cat.items()})
        if len(out) == 1:
            return out[0]
        keys = set().union(*out)
        res = {}
        for k in keys:
            if k in ("r", "r_null"):
                res[k] = np.concatenate([p.get(k, np.zeros(p["t"].size, np.int64) if k == "r"
                                               else np.ones(p["t"].size, bool)) for p in out])
            else:
                res[k] = np.concatenate([p[k] for p in out])
        return res

    def job(self, x, counters, has_recv: bool, extra=None) -> dict:
        """A merged batch (and the extra messages that fall in it) as the plain arrays a worker
        builds its records from (:func:`_encode`); sequences are counted here, in file order."""
        if x is None:
            x = {"t": np.empty(0, np.int64), "code": np.empty(0, np.int64), "ctx": np.empty(0, np.int64),
                 "q": np.empty(0, np.uint8), "v": np.empty(0)}
        t = x["t"]
        n = t.size
        if has_recv and "r" in x:
            r, has_r = x["r"], ~x["r_null"]
        else:
            r, has_r = np.zeros(n, np.int64), np.zeros(n, bool)
        cols = {"t": t, "r": r, "has_r": has_r,
                "chan": x["chan"] if "chan" in x else self.chan_of_name[x["code"]],
                "tail": x["tail"] if "tail" in x else self.tails(x["ctx"], x["q"], x["code"]),
                "v": np.ascontiguousarray(x["v"], np.float64).view(np.uint64)}
        et, echan, epos = np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64)
        xpay, xoff = np.zeros(0, np.uint8), np.zeros(1, np.uint64)
        if extra is not None and extra[0].size:
            et, echan, payload = extra
            epos = np.searchsorted(t, et, side="right")  # after the samples of the same time
            bufs = payload.buffers()
            xoff = np.frombuffer(bufs[1], np.int32, count=len(payload) + 1, offset=payload.offset * 4).astype(np.uint64)
            xpay = np.frombuffer(bufs[2], np.uint8) if bufs[2] is not None else xpay
        # sequences: each channel's next number as this batch starts (the kernel counts on from it)
        seq = counters.copy()
        counters += np.bincount(cols["chan"], minlength=counters.size) + np.bincount(echan, minlength=counters.size)
        # t_grr_s: (t - GRR) / 1e9, the double nearest the exact quotient (as the decimal text of the
        # JSON messages parsed): the kernel's one IEEE division of exact operands is that up to
        # 2**53 ns (104 days); past it (the batch is in time order: its ends tell) Python's
        # correctly rounded int division, for the whole batch
        exact = np.zeros(0)
        if n and max(abs(int(t[0]) - self.grr_ns), abs(int(t[-1]) - self.grr_ns)) > 2**53:
            exact = np.array([(int(v) - self.grr_ns) / S_NS for v in t.tolist()])
        frag, foff, max_tail = self.pool()
        return {**cols, "et": et, "echan": echan, "epos": epos, "seq": seq, "tgrr_exact": exact,
                "base_ns": self.base_ns, "grr_ns": self.grr_ns, "n_chan": counters.size, "xpay": xpay, "xoff": xoff,
                "frag": frag, "foff": foff, "max_tail": max_tail, "free": self._free}


_local = threading.local()


def _encode(job: dict) -> list[tuple]:
    """Build a batch's records and cut them into compressed chunks with their message indexes (a
    worker thread: numba, Arrow, zstd and zlib release the GIL). Returns one tuple a chunk:
    (compressed bytes, first and last log time, CRC of the records, their size, message index)."""
    n = job["t"].size + job["et"].size
    if not n:
        return []
    # the most a record can take: header 31, Timestamp 12, two sint64 keys and varints 22, t_grr_s 9,
    # the tail, the value 8 (and the JSON payloads of the extra messages)
    need = n * (31 + 12 + 22 + 9 + 8 + job["max_tail"]) + job["xpay"].size
    free = job["free"]
    try:  # reuse a buffer: fresh pages cost a page fault each, a third of the building time
        out = free.get_nowait()
    except queue.Empty:
        out = np.empty(0, np.uint8)
    if out.size < need:
        out = np.empty(need, np.uint8)
    try:
        rec_off = np.empty(n + 1, np.uint64)
        log, chan = np.empty(n, np.int64), np.empty(n, np.int64)
        ins = [_ro(job[k]) for k in ("t", "r", "has_r", "chan", "tail", "v", "et", "echan", "epos", "xpay", "xoff")]
        used = _build(*ins, job["seq"], job["base_ns"], job["grr_ns"], MAX_LOG_NS, _ro(job["tgrr_exact"]),
                      _ro(job["frag"]), _ro(job["foff"]), out, rec_off, log, chan)
        cctx = getattr(_local, "cctx", None)
        if cctx is None:  # a compressor is not shared between threads
            cctx = _local.cctx = zstandard.ZstdCompressor(level=ZSTD_LEVEL)
        mv = memoryview(out)[:used]
        chunks = []
        a = 0
        while a < n:
            e = int(np.searchsorted(rec_off, rec_off[a] + np.uint64(CHUNK_BYTES), side="left"))
            e = min(max(e, a + 1), n)
            lo, hi = int(rec_off[a]), int(rec_off[e])
            data = mv[lo:hi]
            index = _message_indexes(chan, log, rec_off, a, e, job["n_chan"])
            chunks.append((cctx.compress(data), int(log[a]), int(log[e - 1]), crc32(data), hi - lo, index))
            a = e
        return chunks
    finally:
        free.put(out)


# --- Foxglove messages beside the samples: Log (events, issues), LocationFix (ground track) -----

# foxglove.Log and foxglove.LocationFix as JSON schemas: the fields, types and enums of Foxglove's
# message definitions (the foxglove-sdk package's foxglove.messages; tests/test_mcap.py builds every
# message of these topics with it and validates it against these schemas)
_TIME_SCHEMA = {"type": "object", "title": "time", "properties": {
    "sec": {"type": "integer", "minimum": 0, "maximum": 2**32 - 1},
    "nsec": {"type": "integer", "minimum": 0, "maximum": S_NS - 1}}}
FOXGLOVE_SCHEMAS = {
    "foxglove.Log": {
        "title": "foxglove.Log", "description": "A log message", "$comment": "Generated by lvdc from Foxglove's Log",
        "type": "object", "properties": {
            "timestamp": {**_TIME_SCHEMA, "description": "Timestamp of log message"},
            "level": {"title": "foxglove.LogLevel", "description": "Log level",
                      "oneOf": [{"title": t, "const": k} for k, t in enumerate(
                          ("UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL"))]},
            "message": {"type": "string", "description": "Log message"},
            "name": {"type": "string", "description": "Process or node name"},
            "file": {"type": "string", "description": "Filename"},
            "line": {"type": "integer", "minimum": 0, "maximum": 2**32 - 1, "description": "Line number in the file"},
        }},
    "foxglove.LocationFix": {
        "title": "foxglove.LocationFix", "description": "A navigation satellite fix for any Global Navigation "
                                                       "Satellite System", "type": "object", "properties": {
            "timestamp": {**_TIME_SCHEMA, "description": "Timestamp of the message"},
            "frame_id": {"type": "string", "description": "Frame for the sensor"},
            "latitude": {"type": "number", "description": "Latitude in degrees"},
            "longitude": {"type": "number", "description": "Longitude in degrees"},
            "altitude": {"type": "number", "description": "Altitude in meters"},
            "position_covariance": {"type": "array", "items": {"type": "number"}, "minItems": 9, "maxItems": 9,
                                    "description": "Position covariance (m^2) defined relative to a tangential "
                                                   "plane through the reported position"},
            "position_covariance_type": {
                "title": "foxglove.LocationFixPositionCovarianceType", "description": "Type of position covariance",
                "oneOf": [{"title": t, "const": k} for k, t in enumerate(
                    ("UNKNOWN", "APPROXIMATED", "DIAGONAL_KNOWN", "KNOWN"))]},
        }},
}
LOG_INFO, LOG_WARNING = 2, 3  # foxglove.LogLevel
# topic -> schema of the extra channels, after the groups' (a group of these names is refused)
EXTRA_TOPICS = {"/lvdc/log/events": "foxglove.Log", "/lvdc/log/issues": "foxglove.Log",
                "/lvdc/ground_track": "foxglove.LocationFix"}
# one fix per second of mission time at most (the first complete position in it): the Map panel
# needs no more, and a 25 Hz track would outnumber the navigation samples it comes from
FIX_PERIOD_NS = S_NS
EVENT_BATCH_ROWS = 8192  # events made into Log messages at a time
# XS, YS and ZS are sent one word apart; a position whose components are further apart than this
# (a gap, another pass) is not one position
TRIPLE_SPAN_NS = 2 * S_NS


def _plain(col) -> bool:
    """Whether every value of a string array (no nulls) is printable ASCII without ``"`` or ``\\``,
    the text ``json.dumps`` leaves as it is: one pass over the array's bytes (issue 17: a pattern
    match a value was most of the events' cost, with a different code in each event)."""
    if len(col) == 0:
        return True
    off = np.frombuffer(col.buffers()[1], np.int32, count=len(col) + 1, offset=col.offset * 4)
    data = col.buffers()[2]
    if data is None or off[-1] == off[0]:
        return True
    b = np.frombuffer(data, np.uint8)[off[0]:off[-1]]
    return bool(np.all((b >= 0x20) & (b <= 0x7E) & (b != 0x22) & (b != 0x5C)))


def _text(col) -> pa.Array:
    """A column as strings, null as "" (the text the messages give for none)."""
    c = pc.fill_null(pc.cast(col, pa.string()), "")
    return c.combine_chunks() if isinstance(c, pa.ChunkedArray) else c


def _lit(col) -> pa.Array:
    """JSON string literals (quoted, escaped) of a string column, as ``json.dumps`` writes them:
    printable ASCII without ``"`` or ``\\`` only quoted (vectorized), any other value escaped by
    ``json.dumps``, once per distinct value."""
    c = _text(col)
    if _plain(c):
        return pc.binary_join_element_wise('"', c, '"', "")
    d = pc.dictionary_encode(c)
    vals = d.dictionary
    lits = pc.binary_join_element_wise('"', vals, '"', "")
    other = pc.invert(pc.match_substring_regex(vals, r"^[\x20\x21\x23-\x5b\x5d-\x7e]*$"))
    if pc.any(other).as_py():
        lits = pc.replace_with_mask(lits, other, pa.array(
            [json.dumps(v) for v in pc.filter(vals, other).to_pylist()], pa.string()))
    return lits.take(d.indices)


def _inner(col) -> pa.Array:
    """The same without the quotes: text to join inside one literal (the column itself when no
    value needs escaping)."""
    c = _text(col)
    return c if _plain(c) else pc.utf8_slice_codeunits(_lit(c), 1, -1)


def _num(a: np.ndarray) -> pa.Array:
    return pc.cast(pa.array(a), pa.string())


def _join(*parts) -> pa.Array:
    return pc.binary_join_element_wise(*parts, "")


def _stamp(log_ns: np.ndarray) -> list:
    return ['{"timestamp":{"sec":', _num(log_ns // S_NS), ',"nsec":', _num(log_ns % S_NS), "}"]


class _Extras:
    """The Log messages of the archive's events and issues, in time order, taken batch by batch."""

    def __init__(self, root: Path, ex: "_Export", chan_events: int, chan_issues: int):
        self.ex, self.chan_events, self.chan_issues = ex, chan_events, chan_issues
        self.pending: list[tuple] = []  # (t, chan, payload) not yet taken, each sorted by t
        self.count = {chan_events: 0, chan_issues: 0}
        self._issues = self._issue_messages(root)
        self._events = self._event_batches(root, self._table_file(root, "events"))
        self._ev = None
        self._ev_ahead = None  # the next batch of event messages being built (a future on ex.reader)

    def _table_file(self, root: Path, table: str) -> Path | None:
        """The table's one file: the one the manifest lists (missing: an error), else one found."""
        listed = [f for f in self.ex.listed if f.startswith(f"{table}/")]
        for f in listed:
            if not (root / f).is_file():
                raise ArchiveError(f"{root / f}: the {table} table the manifest lists is missing; the MCAP was not "
                                   "written")
        files = [root / f for f in listed] or (sorted((root / table).glob("mission=*/*.parquet"))
                                               if (root / table).is_dir() else [])
        if len(files) > 1:
            raise ArchiveError(f"{root / table}: {len(files)} files, expected one {table}.parquet")
        return files[0] if files else None

    def _read(self, path: Path, need: tuple[str, ...]) -> pq.ParquetFile:
        try:
            pf = pq.ParquetFile(path)
        except (OSError, pa.ArrowException) as exc:
            raise ArchiveError(f"{path}: not a readable Parquet file ({exc}); the MCAP was not written") from exc
        missing = set(need) - set(pf.schema_arrow.names)
        if missing:
            raise ArchiveError(f"{path}: no column {', '.join(sorted(missing))} (expected the archive's "
                               f"{path.parent.parent.name} table: {', '.join(need)}); the MCAP was not written")
        return pf

    def _event_batches(self, root: Path, path: Path | None):
        if path is None:
            return
        cols = ("time", "t_grr_s", "kind", "name", "code_octal", "station", "pass_id")
        pf = self._read(path, cols)
        try:
            # small batches: the first samples batch waits for the first events batch, which took
            # 0.28 s at the samples' batch size (65,536 events of the 10 M-word bench) while every
            # stream's first batch was read; the events are cut by time (until), so their batch
            # size does not change a byte of the file (issue 17)
            rows = min(self.ex.batch_rows, EVENT_BATCH_ROWS)
            if _Stream._sorted(pf, self.ex.batch_rows):
                batches = pf.iter_batches(batch_size=rows, columns=list(cols))
            else:  # not in time order (not a table the archive writes): a table of events fits in memory
                batches = pf.read(columns=list(cols)).sort_by("time").to_batches(max_chunksize=rows)
            for b in batches:
                yield self._event_messages(b)
        except pa.ArrowException as exc:
            raise ArchiveError(f"{path}: damaged ({exc}); the MCAP was not written") from exc

    def _event_messages(self, b: pa.RecordBatch):
        t = b.column("time").cast(pa.int64())
        keep = np.flatnonzero(t.is_valid().to_numpy(zero_copy_only=False))  # an event without a time is not placed
        b = b.take(pa.array(keep))
        t = b.column("time").cast(pa.int64()).to_numpy(zero_copy_only=False)
        log = np.clip(t - self.ex.base_ns, 0, MAX_LOG_NS)
        if self.ex.file_of:  # each pass's recording file, looked up once a pass (a column of few values)
            pid = pc.dictionary_encode(pc.cast(b.column("pass_id"), pa.string()))
            pid = pid.combine_chunks() if isinstance(pid, pa.ChunkedArray) else pid
            files = [self.ex.file_of.get(p, "") for p in pid.dictionary.to_pylist()]
            if pid.null_count:
                files.append(self.ex.file_of.get(None, ""))
            file = pa.array(files).take(_filled(pid.indices, len(files) - 1))
        else:
            file = pa.array([""] * len(b), pa.string())
        kind = _inner(b.column("kind"))
        payload = _join(*_stamp(log), f',"level":{LOG_INFO},"message":"', _inner(b.column("name")), " (",
                        kind, ", code ", _inner(b.column("code_octal")), ") at GRR",
                        pc.if_else(pc.less(b.column("t_grr_s"), 0), "", "+"), _num(b.column("t_grr_s").to_numpy(zero_copy_only=False)),
                        " s, received at ", _inner(b.column("station")), " in pass ", _inner(b.column("pass_id")),
                        '","name":"events/', kind, '","file":', _lit(file), ',"line":0}')
        return t, np.full(t.size, self.chan_events, np.int64), payload

    def _issue_messages(self, root: Path):
        path = self._table_file(root, "issues")
        if path is None:
            return None
        cols = ("file", "station", "pass_id", "byte_offset", "frame", "kind", "detail")
        try:
            tab = self._read(path, cols).read(columns=list(cols))
        except pa.ArrowException as exc:
            raise ArchiveError(f"{path}: damaged ({exc}); the MCAP was not written") from exc
        if not tab.num_rows:
            return None
        # an issue has no time of its own: it is placed at the start of its pass (GRR if none)
        start = {}
        for p in self.ex.passes:
            s = p.get("first_frame_utc") or p.get("acquisition_utc")
            if p.get("pass_id") and isinstance(s, str):
                try:
                    start[p["pass_id"]] = int(np.datetime64(s.rstrip("Z"), "ns").astype(np.int64))
                except ValueError:
                    pass
        t = np.array([start.get(p, self.ex.grr_ns) for p in tab.column("pass_id").cast(pa.string()).to_pylist()],
                     np.int64)
        order = np.argsort(t, kind="stable")
        tab, t = tab.take(pa.array(order)), t[order]
        log = np.clip(t - self.ex.base_ns, 0, MAX_LOG_NS)
        num = {c: pc.cast(pc.fill_null(tab.column(c), -1), pa.string()) for c in ("frame", "byte_offset")}
        payload = _join(*_stamp(log), f',"level":{LOG_WARNING},"message":"', _inner(tab.column("kind")), ": ",
                        _inner(tab.column("detail")), " (station ", _inner(tab.column("station")), ", pass ",
                        _inner(tab.column("pass_id")), ", frame ", num["frame"], ", byte ", num["byte_offset"],
                        ')","name":"issues/', _inner(tab.column("kind")), '","file":', _lit(tab.column("file")),
                        ',"line":0}')
        if isinstance(payload, pa.ChunkedArray):
            payload = payload.combine_chunks()
        return t, np.full(t.size, self.chan_issues, np.int64), payload

    def prefetch(self, pool) -> None:
        """Start building the first batch of event messages on ``pool`` (idle while the streams'
        first batches are read): it checks the table's order, 0.15 s at 10 M words, and the
        first samples batch waits for it (issue 17)."""
        if self._events is not None and self._ev_ahead is None:
            self._ev_ahead = pool.submit(next, self._events, None)

    def _next_events(self):
        """The next batch of event messages, the one after it built meanwhile on the export's
        reader thread (Arrow's string kernels run without the GIL)."""
        if self._events is None:
            return None
        reader = self.ex.reader
        if reader is None:
            return next(self._events, None)
        ev = (self._ev_ahead or reader.submit(next, self._events, None)).result()
        self._ev_ahead = reader.submit(next, self._events, None) if ev is not None else None
        return ev

    def until(self, t_max: int | None) -> list[tuple]:
        """The pending messages with time <= t_max (all with None): [(t, chan, payload)]."""
        while True:  # events: read on until a batch reaches past t_max
            if self._ev is None:
                self._ev = self._next_events()
                if self._ev is None:
                    self._events = None
                    break
            self.pending.append(self._ev)
            last = self._ev[0][-1] if self._ev[0].size else None
            self._ev = None
            if t_max is not None and last is not None and last > t_max:
                break
        if self._issues is not None:
            self.pending.append(self._issues)
            self._issues = None
        out, keep = [], []
        for t, ch, pay in self.pending:
            m = t.size if t_max is None else int(np.searchsorted(t, t_max, side="right"))
            if m:
                out.append((t[:m], ch[:m], pay.slice(0, m)))
            if m < t.size:
                keep.append((t[m:], ch[m:], pay.slice(m)))
        self.pending = keep
        for t, ch, _ in out:
            self.count[int(ch[0])] += t.size
        return out


class _Track:
    """The ground track: the decoded position (XS, YS, ZS, space-fixed) as latitude, longitude and
    height (``lvdc.telemetry.geo.PadFrame``), one fix a second at most."""

    def __init__(self, ex: "_Export", chan: int):
        self.ex, self.chan = ex, chan
        self.codes = np.array([ex.name_code.get(n, -1) for n in ("XS", "YS", "ZS")], np.int64)
        self.on = bool((self.codes >= 0).all())
        self.comp_of_code = np.full(len(ex.rows), -1, np.int64)
        if self.on:
            self.comp_of_code[self.codes] = np.arange(3)
        self.val = np.full(3, np.nan)
        self.t = np.full(3, np.iinfo(np.int64).min // 2)
        self.last_bin = None
        self.count = 0
        self.frame = PadFrame()

    def fixes(self, x) -> list[tuple]:
        if not self.on or x is None:
            return []
        # any value can arrive (a damaged word, an absurd position): what overflows is not finite and
        # is dropped below, without a warning
        with np.errstate(all="ignore"):
            return self._fixes(x)

    def _fixes(self, x) -> list[tuple]:
        state_bin = np.array([0 if self.last_bin is None else self.last_bin, self.last_bin is not None], np.int64)
        idx, r = _track_scan(_ro(x["code"]), _ro(self.comp_of_code), _ro(x["t"]), _ro(x["v"]), self.val, self.t, state_bin, self.ex.grr_ns,
                             FIX_PERIOD_NS, TRIPLE_SPAN_NS, MIN_POSITION_RADIUS_M ** 2)
        if state_bin[1]:
            self.last_bin = int(state_bin[0])
        if not idx.size:
            return []
        t = x["t"]
        lat, lon, h = self.frame.to_geodetic((t[idx] - self.ex.grr_ns) / 1e9, r)
        good = np.isfinite(lat) & np.isfinite(lon) & np.isfinite(h)
        idx, lat, lon, h = idx[good], lat[good], lon[good], h[good]
        if not idx.size:
            return []
        log = np.clip(t[idx] - self.ex.base_ns, 0, MAX_LOG_NS)
        payload = _join(*_stamp(log), ',"frame_id":"earth","latitude":', _num(lat), ',"longitude":', _num(lon),
                        ',"altitude":', _num(h), ',"position_covariance":[0,0,0,0,0,0,0,0,0],'
                        '"position_covariance_type":0}')
        self.count += idx.size
        return [(t[idx], np.full(idx.size, self.chan, np.int64), payload)]


@njit(cache=True, nogil=True, error_model="numpy")
def _track_scan(code, comp_of_code, t, v, val, tv, state_bin, grr_ns, period_ns, span_ns, min_r2):
    """The rows of a batch that are ground-track fixes, in one pass: at each XS, YS or ZS row
    (``comp_of_code[code]`` 0, 1, 2; -1 for another quantity) the latest of each component (``val``, ``tv``: carried across batches) is a
    position if all three are finite, at least ``sqrt(min_r2)`` from the centre and taken within
    ``span_ns``; the first such row
    in each ``period_ns`` bin of mission time after the last fix's (``state_bin``: bin, have one) is
    a fix. Returns the rows and their positions (n, 3)."""
    n = t.size
    rows = np.empty(n, np.int64)
    pos = np.empty((n, 3))
    k = 0
    for i in range(n):
        c = comp_of_code[code[i]]
        if c < 0:
            continue
        val[c] = v[i]
        tv[c] = t[i]
        x, y, z = val[0], val[1], val[2]
        if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(z)):
            continue
        # geo.plausible_position's rule (one for the report's map and this track): at least
        # MIN_POSITION_RADIUS_M from the centre, else damaged navigation, not a place
        if max(tv[0], tv[1], tv[2]) - min(tv[0], tv[1], tv[2]) > span_ns or not x * x + y * y + z * z >= min_r2:
            continue
        b = (t[i] - grr_ns) // period_ns
        if state_bin[1] and b <= state_bin[0]:
            continue
        state_bin[0], state_bin[1] = b, 1
        rows[k] = i
        pos[k, 0], pos[k, 1], pos[k, 2] = x, y, z
        k += 1
    return rows[:k], pos[:k]


def _combine(parts: list[tuple]):
    """One (t, chan, payload) of several, in time order (ties: in the order given)."""
    if not parts:
        return None
    t = np.concatenate([p[0] for p in parts])
    ch = np.concatenate([p[1] for p in parts])
    pay = pa.concat_arrays([p[2].cast(pa.string()) for p in parts])
    order = np.argsort(t, kind="stable")
    if not np.array_equal(order, np.arange(t.size)):
        t, ch, pay = t[order], ch[order], pay.take(pa.array(order))
    return t, ch, pay


# --- the file ---------------------------------------------------------------------------------------

SYNC_AHEAD_BYTES = 64 << 20  # written this much more since the last: the syncer thread fdatasyncs


DIRECT_ALIGN = 4096  # O_DIRECT's alignment of buffer, length and offset (the largest logical block size in use)
DIRECT_BUFFER_BYTES = 8 << 20  # staged and written in pieces of this size


class _DirectWriter:
    """Writes a new file past the page cache (Linux ``O_DIRECT``) through an aligned staging buffer.

    Issue 17: copying the export's 600 MB into the page cache was the process's largest kernel
    cost (perf: ``copy_folio_from_iter_atomic``, 15 % of a 10 M-word export's samples), and it grew
    with the page cache the machine held (``dd`` of 629 MB on the development machine: 0.07-0.10 s
    of system time with ``oflag=direct``, 0.16 s buffered when quiet, 4.8 s once memory was
    short); the fsync at the end then has no data left to write either. The staging copy is a
    user-space ``memcpy`` (about 0.06 s for the same bytes). Where the flag is not there or not
    taken (tmpfs, another system, a first write refused) it writes through ``f`` as any file,
    and the last part (not a whole block) always does, so the bytes are the same either way."""

    def __init__(self, f, io=None):
        self.f, self.fd, self.io = f, f.fileno(), io
        # two staging buffers when an ``io`` thread writes them: one fills while the other is written
        self.bufs = []
        for _ in range(2 if io is not None else 1):
            raw = np.empty(DIRECT_BUFFER_BYTES + DIRECT_ALIGN, np.uint8)
            a = -raw.ctypes.data % DIRECT_ALIGN
            self.bufs.append(raw[a:a + DIRECT_BUFFER_BYTES])
        self.buf, self.n, self.busy, self._rest = self.bufs[0], 0, None, None
        self.direct = f.tell() == 0 and self._set_direct(True)

    def _set_direct(self, on: bool) -> bool:
        flag = getattr(os, "O_DIRECT", 0)
        if not flag or fcntl is None:
            return False
        try:
            fl = fcntl.fcntl(self.fd, fcntl.F_GETFL)
            fcntl.fcntl(self.fd, fcntl.F_SETFL, fl | flag if on else fl & ~flag)
            return on
        except OSError:
            return False

    def write(self, data) -> None:
        if not self.direct:
            self.f.write(data)
            return
        src = np.frombuffer(data, np.uint8) if not isinstance(data, np.ndarray) else data.reshape(-1).view(np.uint8)
        k = 0
        while k < src.size:
            m = min(src.size - k, self.buf.size - self.n)
            self.buf[self.n:self.n + m] = src[k:k + m]
            self.n += m
            k += m
            if self.n == self.buf.size:
                self._write_buffer()
                if not self.direct:  # refused: the staged bytes went through f, and so does the rest
                    self.f.write(src[k:])
                    return

    def _wait(self) -> None:
        if self.busy is not None:
            busy, self.busy = self.busy, None
            if not busy.result():
                self._refused()

    def _write_buffer(self) -> None:
        """The full staging buffer to the file: on the ``io`` thread (the other buffer fills
        meanwhile), or here."""
        self._wait()
        if not self.direct:
            self.f.write(memoryview(self.buf)[:self.n])
        elif self.io is None:
            ok, self.n = self._write_all(self.buf, self.n), 0
            if not ok:
                self._refused()
        else:
            self.busy = self.io.submit(self._write_all, self.buf, self.n)
            self.buf = self.bufs[1] if self.buf is self.bufs[0] else self.bufs[0]
        self.n = 0

    def _write_all(self, buf, n) -> bool:
        view, done = memoryview(buf)[:n], 0
        try:
            while done < n:
                done += os.write(self.fd, view[done:])
        except OSError:
            if done % DIRECT_ALIGN:  # pragma: no cover - a short write, then a refusal: not seen
                raise
            self._rest = view[done:]  # refused (a file system that takes the flag, not the writes)
            return False
        return True

    def _refused(self) -> None:
        """Buffered from here on, starting with what the refused write held."""
        self.direct = self._set_direct(False)
        rest, self._rest = self._rest, None
        pending = memoryview(self.buf)[:self.n]  # staged after it (the other buffer)
        self.f.write(rest)
        self.f.write(pending)
        self.n = 0

    def close(self) -> None:
        """The staged rest (buffered: not a whole block); then ``f`` is a plain file again."""
        self._wait()
        if self.direct:
            self.direct = self._set_direct(False)
            self.f.write(memoryview(self.buf)[:self.n])
            self.n = 0


class _File:
    """The MCAP records around the message chunks (mcap's own record classes), with its indexes."""

    def __init__(self, f, syncer=None):
        self.f, self.pos = f, 0
        # the file's data goes to disk during the export, on a thread of its own (``syncer``), so
        # the fsync at its end (atomic_file) has only the last part left (0.22 s of 600 MB at 10 M
        # words with both cores idle, issue 17): written past the page cache, that thread does the
        # writes themselves; else it fdatasyncs every SYNC_AHEAD_BYTES of buffered writes
        self._syncer, self._synced, self._sync_busy = syncer, 0, None
        self.out = _DirectWriter(f, syncer)
        if self.out.direct:  # its data reaches the disk as it is written: nothing to sync ahead
            self._syncer = None
        self.rb = RecordBuilder()
        self.chunk_indexes: list[ChunkIndex] = []
        self.metadata_indexes: list[MetadataIndex] = []
        self.cctx = zstandard.ZstdCompressor(level=ZSTD_LEVEL)
        self.start_ns = None
        self.end_ns = 0

    def flush(self):
        self.write(self.rb.end())

    def write(self, data) -> None:
        self.out.write(data)
        self.pos += len(data)  # counted: BufferedWriter.tell() was 10 % of the main thread's time

    def tell(self) -> int:
        return self.pos

    def write_chunks(self, chunks: list[tuple]):
        """Write encoded chunks (:func:`_encode`) and their message indexes, in order."""
        for data, start, end, crc, size, index in chunks:
            if self.start_ns is None:
                self.start_ns = start
            self.end_ns = end
            self.flush()
            chunk_start = self.tell()
            # the Chunk record (MCAP spec: opcode, length; start, end, uncompressed size, CRC,
            # compression, records), its header packed here so the compressed bytes are not copied
            body = 8 + 8 + 8 + 4 + 4 + 4 + 8 + len(data)
            self.write(struct.pack("<BQQQQII4sQ", Opcode.CHUNK, body, start, end, size, crc, 4, b"zstd", len(data)))
            self.write(data)
            chunk_len = 9 + body
            idx_start = self.tell()
            records, chans, rel = index
            offsets = dict(zip(chans.tolist(), (rel + idx_start).tolist()))
            self.write(records)
            self.chunk_indexes.append(ChunkIndex(
                message_start_time=start, message_end_time=end, chunk_start_offset=chunk_start,
                chunk_length=chunk_len, message_index_offsets=offsets, message_index_length=records.size,
                compression="zstd", compressed_size=len(data), uncompressed_size=size))
        if self._syncer is not None and self.pos - self._synced >= SYNC_AHEAD_BYTES and (
                self._sync_busy is None or self._sync_busy.done()):
            self.f.flush()
            self._synced = self.pos
            self._sync_busy = self._syncer.submit(os.fdatasync, self.f.fileno())

    def finish(self, schemas, channels, counts: dict[int, int], metadata_count: int):
        DataEnd(0).write(self.rb)
        self.flush()
        summary_start = self.tell()
        sb = RecordBuilder()
        offsets = []

        def group(op, records):
            start = sb.count
            for rec in records:
                rec.write(sb)
            offsets.append(SummaryOffset(group_opcode=op, group_start=summary_start + start,
                                         group_length=sb.count - start))

        n = sum(counts.values())
        group(Opcode.SCHEMA, schemas)
        group(Opcode.CHANNEL, channels)
        group(Opcode.STATISTICS, [Statistics(
            attachment_count=0, channel_count=len(channels), channel_message_counts={c: k for c, k in counts.items() if k},
            chunk_count=len(self.chunk_indexes), message_count=n, metadata_count=metadata_count,
            message_start_time=self.start_ns or 0, message_end_time=self.end_ns, schema_count=len(schemas))])
        group(Opcode.CHUNK_INDEX, self.chunk_indexes)
        group(Opcode.METADATA_INDEX, self.metadata_indexes)
        summary_offset_start = summary_start + sb.count
        for o in offsets:
            o.write(sb)
        data = sb.end()
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start),
                         zlib.crc32(data))
        self.write(data)
        Footer(summary_start=summary_start, summary_offset_start=summary_offset_start, summary_crc=crc).write(self.rb)
        self.flush()
        self.write(MCAP0_MAGIC)
        self.out.close()


# the Plot panels of the layout written beside the MCAP: (title, quantities); a quantity the
# dictionary does not hold is left out, and a plot left with none
LAYOUT_PLOTS = (
    ("Position, space-fixed", ("XS", "YS", "ZS")),
    ("Velocity, space-fixed", ("XDS", "YDS", "ZDS")),
    ("Attitude command chi", ("CHIX", "CHIY", "CHIZ")),
    ("Gimbal angles", ("THETX", "THETY", "THETZ")),
    ("IGM times to go", ("T1I", "T2I")),
)


def layout_path(mcap_path: str | Path) -> Path:
    """Where the Foxglove layout of an MCAP file goes: ``FILE.layout.json`` beside ``FILE.mcap``."""
    p = Path(mcap_path)
    return p.with_name(p.stem + ".layout.json") if p.suffix else p.with_name(p.name + ".layout.json")


def check_layout_path(mcap_path: str | Path) -> Path:
    """The layout path, refused (:class:`ArchiveError`) if a file there is not a layout lvdc wrote."""
    lp = layout_path(mcap_path)
    if lp.is_dir():
        raise ArchiveError(f"{lp} is a folder: the MCAP's Foxglove layout goes there; choose another MCAP name")
    if lp.exists():
        try:  # one lvdc wrote: a Foxglove layout (version 1) that shows the MCAP's ground track topic
            text = lp.read_text()
            ours = json.loads(text).get("version") == 1 and '"/lvdc/ground_track"' in text
        except (OSError, ValueError, AttributeError):
            ours = False
        if not ours:
            raise ArchiveError(f"{lp} exists and is not a layout lvdc wrote: lvdc writes the MCAP's Foxglove layout "
                               "there and does not replace another file; move it or choose another MCAP name")
    return lp


def _layout(ex: "_Export") -> dict:
    """A Foxglove layout (version 1, as foxglove.layouts writes it): the key quantities plotted, the
    ground track on a map, the events and the issues as logs."""
    row = {r["name"]: r for r in ex.rows}

    def panel(kind: str, title: str, config: dict) -> dict:
        return {"proportion": 1, "content": {"type": "panel", "panelType": kind, "config": config, "title": title,
                                             "version": 1}}

    plots = []
    for title, names in LAYOUT_PLOTS:
        have = [n for n in names if n in row]
        if not have:
            continue
        units = sorted({row[n]["unit"] for n in have})
        series = [{"value": f"/lvdc/{row[n]['group']}.{ex.fields[n]}", "label": f"{n} [{row[n]['unit']}]"}
                  for n in have]
        plots.append(panel("Plot", f"{title} [{', '.join(units)}]", {"paths": series}))
    side = [panel("Map", "Ground track", {"followTopic": "/lvdc/ground_track"}),
            panel("Log", "Events", {"topicToRender": "/lvdc/log/events"}),
            panel("Log", "Issues", {"topicToRender": "/lvdc/log/issues"})]
    content = {"type": "split", "direction": "row", "items": [
        {"proportion": 2, "content": {"type": "split", "direction": "column", "items": plots}},
        {"proportion": 1, "content": {"type": "split", "direction": "column", "items": side}}]}
    return {"version": 1, "content": content}


def _open_streams(root: Path, manifest: dict, ex: "_Export", batch_rows: int) -> list:
    samples_dir = root / "samples"
    listed = [f for f in manifest.get("files", []) if isinstance(f, str) and f.startswith("samples/")]
    missing = [f for f in listed if not (root / f).is_file()]
    if missing:
        raise ArchiveError(f"{root}: {len(missing)} samples file(s) the manifest lists are missing ({missing[0]}, ...); "
                           "the MCAP was not written")
    files = []
    try:
        if samples_dir.is_dir():
            dset = ds.dataset(samples_dir, format="parquet", partitioning="hive")
            for frag in sorted(dset.get_fragments(), key=lambda fr: fr.path):
                keys = ds.get_partition_keys(frag.partition_expression)
                files.append((Path(frag.path), str(keys.get("station", ""))))
        return [_Stream(p, st, ex, batch_rows) for p, st in files]
    except (OSError, pa.ArrowException) as exc:
        raise ArchiveError(f"{samples_dir}: a samples file is not readable Parquet ({exc}); the MCAP was not "
                           "written") from exc


def _return_freed_memory() -> None:
    """What the decode before the export freed goes back to the system first: Arrow keeps freed
    pages in its pool and glibc its freed heap. `lvdc decode --mcap` runs both in one process, and
    its peak is what the user meets (issue 17: under 1.5 GB on 50 M words)."""
    pa.default_memory_pool().release_unused()
    return_freed_memory()


def write_mcap(archive_dir: str | Path, path: str | Path, *, _batch_rows: int = _BATCH_ROWS) -> dict:
    """Write ``path`` from ``archive_dir``'s samples, events and issues, and its Foxglove layout
    beside it (:func:`layout_path`); returns a summary for the manifest.

    The summary: ``file``, ``layout``, ``messages`` (all), ``sample_messages``, ``log_messages``
    (events and issues), ``location_fixes``, ``channels``, ``messages_per_channel`` (topic ->
    count), ``log_time_epoch``, ``samples_bad_time`` and ``samples_unknown_name`` (left out), and
    ``issues``, the rows (keys of the archive's issues table) saying which samples were left out.
    A table the archive's manifest lists that is missing or damaged raises :class:`ArchiveError`,
    and no MCAP (or layout) is left behind.
    """
    _return_freed_memory()
    # Arrow's allocations for the export from the system allocator, not its default (mimalloc): this
    # machine's kernel gives mimalloc's arenas transparent huge pages (THP "madvise"), and the first
    # touch of each zeroes 2 MiB: 1.9 s of kernel time on 10 M words, every export in a fresh process
    # (perf: clear_page_erms under do_huge_pmd_anonymous_page; issue 17). Arrow buffers keep the pool
    # they came from, so the default pool is put back after the export.
    # NumPy's batch arrays likewise not in huge pages, freed ones reused (lvdc._heap)
    previous = pa.default_memory_pool()
    pa.set_memory_pool(pa.system_memory_pool())
    try:
        with keep_freed_memory():
            return _write_mcap(archive_dir, path, _batch_rows)
    finally:
        pa.set_memory_pool(previous)


def _write_mcap(archive_dir, path, _batch_rows: int) -> dict:
    root = Path(archive_dir)
    try:
        manifest = json.loads((root / "manifest.json").read_text())
        dict_rows = json.loads((root / "_dictionary.json").read_text())
    except (OSError, ValueError) as exc:
        raise ArchiveError(f"{root}: not a readable archive (manifest.json, _dictionary.json): {exc}") from exc
    ex = _Export(manifest, dict_rows, _batch_rows)
    clash = sorted(set(EXTRA_TOPICS) & {f"/lvdc/{g}" for g in ex.groups})
    if clash:
        raise ArchiveError(f"the dictionary has a group whose topic {clash[0]} is the MCAP's own (events, issues, "
                           "ground_track): rename the group")
    streams = _open_streams(root, manifest, ex, _batch_rows)
    has_recv = any(s.has_receipt for s in streams)
    out = Path(path)
    lp = check_layout_path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    sha = manifest["dictionary"]["sha256"]
    n_groups = len(ex.groups)
    chan_of_topic = {t: n_groups + 1 + k for k, t in enumerate(EXTRA_TOPICS)}
    extras = _Extras(root, ex, chan_of_topic["/lvdc/log/events"], chan_of_topic["/lvdc/log/issues"])
    track = _Track(ex, chan_of_topic["/lvdc/ground_track"])
    counters = np.zeros(n_groups + 1 + len(EXTRA_TOPICS), np.int64)
    with atomic_file(out) as f, ThreadPoolExecutor(max_workers=WORKERS) as pool, \
            ThreadPoolExecutor(max_workers=1) as reader, ThreadPoolExecutor(max_workers=1) as writer, \
            ThreadPoolExecutor(max_workers=1) as assembler, ThreadPoolExecutor(max_workers=1) as syncer:
        ex.reader, ex.first_pool = reader, pool
        mf = _File(f, syncer)
        mf.write(MCAP0_MAGIC)
        Header(profile="", library=f"lvdc/{__version__}").write(mf.rb)
        schemas, channels = [], []
        for k, g in enumerate(ex.groups):
            rows = [r for r in dict_rows if r["group"] == g]
            msg = ex.messages[g]
            sch = Schema(id=k + 1, name=f"lvdc.{msg}", encoding="protobuf",
                         data=_descriptor_set(msg, rows, ex.fields, has_recv))
            meta = {"units": json.dumps({ex.fields[r["name"]]: r["unit"] for r in rows}),
                    "mnemonics": json.dumps({ex.fields[r["name"]]: r["name"] for r in rows}),
                    "id_octal": json.dumps({ex.fields[r["name"]]: r.get("id_octal", "") for r in rows}),
                    "dictionary_sha256": sha, "log_time_epoch": ex.epoch}
            schemas.append(sch)
            channels.append(Channel(id=k + 1, topic=f"/lvdc/{g}", message_encoding="protobuf", schema_id=k + 1,
                                    metadata=meta))
        fox_id = {}
        for name in dict.fromkeys(EXTRA_TOPICS.values()):
            fox_id[name] = n_groups + 1 + len(fox_id)
            schemas.append(Schema(id=fox_id[name], name=name, encoding="jsonschema",
                                  data=json.dumps(FOXGLOVE_SCHEMAS[name]).encode()))
        for topic, name in EXTRA_TOPICS.items():
            channels.append(Channel(id=chan_of_topic[topic], topic=topic, message_encoding="json",
                                    schema_id=fox_id[name], metadata={"log_time_epoch": ex.epoch}))
        for rec in schemas + channels:
            rec.write(mf.rb)
        mf.flush()
        md_start = mf.tell()
        Metadata(name="lvdc", metadata={
            "mission": str(manifest["mission"]), "dictionary": manifest["dictionary"]["name"],
            "dictionary_sha256": sha, "log_time_epoch": ex.epoch, "grr_utc": str(manifest.get("grr_utc", "")),
            "grr_utc_ns": str(ex.grr_ns)}).write(mf.rb)
        mf.metadata_indexes.append(MetadataIndex(offset=md_start, length=mf.rb.count, name="lvdc"))
        mf.flush()
        # the reader thread reads and prepares each stream's batches; the main thread merges them;
        # the assembler thread, in batch order, adds the Log and LocationFix messages of a batch's
        # time (the track's state and the sequence numbers carry from batch to batch) and hands the
        # batch to one of WORKERS threads, which build and compress it; the writer thread writes the
        # chunks in batch order. At most WORKERS + 1 batches in flight (memory flat); the whole
        # file is in log_time order.
        def assemble(x):
            more = _combine(extras.until(None if x is None else int(x["t"][-1])) + track.fixes(x))
            if x is None and more is None:
                return None
            return pool.submit(_encode, ex.job(x, counters, has_recv, more))

        def write(assembled):
            encoded = assembled.result()
            if encoded is not None:
                mf.write_chunks(encoded.result())

        inflight: deque = deque()
        extras.prefetch(pool)
        try:
            for x in ex.merged(streams):
                inflight.append(writer.submit(write, assembler.submit(assemble, x)))
                if len(inflight) > WORKERS:
                    inflight.popleft().result()
            inflight.append(writer.submit(write, assembler.submit(assemble, None)))
            while inflight:
                inflight.popleft().result()
        except pa.ArrowException as exc:
            raise ArchiveError(f"{root}: a table could not be read to the end ({exc}); the MCAP was not written") \
                from exc
        counts = {c: int(counters[c]) for c in range(1, counters.size)}
        mf.finish(schemas, channels, counts, metadata_count=1)
        atomic_write_text(lp, json.dumps(_layout(ex), indent=1) + "\n")
    issues = [{k: v for k, v in i.items() if not k.startswith("_")} for i in ex.issues]
    topics = [f"/lvdc/{g}" for g in ex.groups] + list(EXTRA_TOPICS)
    samples = int(counters[1:n_groups + 1].sum())
    return {"file": str(out), "layout": str(lp), "messages": int(counters.sum()), "sample_messages": samples,
            "log_messages": sum(extras.count.values()), "location_fixes": track.count, "channels": len(channels),
            "messages_per_channel": {t: int(counters[k + 1]) for k, t in enumerate(topics) if counters[k + 1]},
            "log_time_epoch": ex.epoch, "samples_bad_time": ex.bad, "samples_unknown_name": ex.unknown,
            "issues": issues}

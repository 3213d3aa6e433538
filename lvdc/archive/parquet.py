"""The archive on disk: a hive-partitioned Parquet dataset and its manifest.

Layout (docs/archive.md)::

    ARCHIVE/
      .lvdc-archive                                   marker: this folder is an lvdc archive (lvdc may replace it)
      manifest.json                                   counts that reconcile, outputs, dictionary identity
      _dictionary.json                                the dictionary the values were decoded with
      samples/mission=M/station=S/<pass_id>.parquet   long table, one row per sample, sorted by time
      samples/mission=M/station=S/compressed.parquet  samples reconstructed from the compression dumps
      duplicates/mission=M/station=S/<pass_id>.parquet  the pass's copies of words samples/ keeps from another pass
      quarantine/mission=M/station=S/<pass_id>.parquet  words that are not samples, with their bytes and reason
      groups/<group>/mission=M/station=S/<pass_id>.parquet  wide table per measurement group, each value at its time
      groups/<group>/mission=M/station=S/@small_passes.parquet  the same for the station's passes of few rows
      events/mission=M/events.parquet                 discretes, interrupts, switch selector, commands, stations
      issues/mission=M/issues.parquet                 everything that could not be decoded or trusted

Every file is written to a temporary name in its folder, fsynced and renamed (:mod:`lvdc._files`:
``atomic_path``, or ``temporary_name`` and ``commit_file`` for the streaming writers); the archive as a whole is assembled in a temporary folder and moved into
place when complete (lvdc.archive.build), so an interrupted run leaves the old archive or none.
Times: ``time`` is ``timestamp[ns, tz=UTC]``, the sample time; ``t_grr_s`` is float64 seconds from
guidance reference release. Units, descriptions and the dictionary's identity are in Arrow field
metadata and in the file's key-value metadata (``lvdc.columns``, ``lvdc.dictionary``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from numba import njit

from lvdc._files import atomic_path, commit_file, temporary_name
from lvdc.decoders.decode import QUALITY_FLAGS, SampleBatch
from lvdc.telemetry.dictionary import Dictionary
from lvdc.telemetry.recording import Issue

__all__ = ["SAMPLE_SCHEMA", "QUARANTINE_SCHEMA", "SamplesWriter", "WideWriter", "WideRows", "SmallPassesWriter",
           "SMALL_PASS_ROWS", "SMALL_PASSES_FILE", "QuarantineWriter", "write_table", "events_table", "issues_table"]

_TS = pa.timestamp("ns", tz="UTC")
_STR = pa.dictionary(pa.int32(), pa.string())


def _field(name: str, typ, unit: str, description: str) -> pa.Field:
    return pa.field(name, typ, metadata={b"unit": unit.encode(), b"description": description.encode()})


SAMPLE_SCHEMA = pa.schema([
    _field("time", _TS, "ns UTC", "sample time: when the LVDC took the value (for a real-time word, when it was "
           "sent and received; for a reconstructed sample, its tick time), on the reference clock"),
    _field("receipt_time", _TS, "ns UTC", "ground receipt time, corrected to the reference clock: equal to time for "
           "a real-time word; for a reconstructed sample, the receipt of its block's last word (null if unknown)"),
    _field("t_grr_s", pa.float64(), "s", "sample time as mission time from guidance reference release"),
    _field("id_octal", _STR, "", "identification code, mode << 9 | channel, 4 octal digits"),
    _field("name", _STR, "", "dictionary mnemonic"),
    _field("value", pa.float64(), "see lvdc.units", "engineering value in the quantity's unit (lvdc.units)"),
    _field("raw", pa.uint32(), "", "the 26-bit data word as received (two's complement)"),
    _field("source", _STR, "", "realtime, or compressed (reconstructed from a compression dump)"),
    _field("pass_id", _STR, "", "station pass the sample was taken from"),
    _field("quality", pa.uint8(), "flags", "bit flags: " + ", ".join(f"{v}={k}" for k, v in QUALITY_FLAGS.items())),
    _field("frame", pa.int64(), "", "frame counter of the station recording"),
    _field("byte_offset", pa.int64(), "bytes", "offset of the word in its recording file"),
])
QUARANTINE_SCHEMA = pa.schema([
    _field("receipt_time", _TS, "ns UTC", "ground receipt time of the word's frame, corrected to the reference "
           "clock (null if unknown)"),
    _field("pass_id", _STR, "", "station pass the word was read from"),
    _field("file", _STR, "", "the recording"),
    _field("byte_offset", pa.int64(), "bytes", "offset of the word in its recording file"),
    _field("frame", pa.int64(), "", "frame counter of the station recording (-1 if unknown)"),
    _field("slot", pa.int64(), "", "word slot within the frame"),
    _field("raw", pa.binary(5), "", "the 5 bytes of the 40-bit telemetry word as recorded (bit 39 first)"),
    _field("reason", _STR, "", "why it is not a sample: parity, unknown_id or untimed_frame (docs/dev/trust.md)"),
])

def _kv(dictionary: Dictionary, columns: dict | str, extra: dict | None = None) -> dict:
    """A file's key-value metadata; ``columns`` as a dict, or its JSON text made once (the writers
    of every pass share it: issue 17, per-pass overhead)."""
    meta = {
        "lvdc.dictionary": json.dumps({"name": dictionary.name, "sha256": dictionary.sha256}),
        "lvdc.columns": columns if isinstance(columns, str) else json.dumps(columns),
    }
    for k, v in (extra or {}).items():
        meta[f"lvdc.{k}"] = json.dumps(v)
    return meta


# statistics (min/max per row group) where queries prune on them; computing them for every column
# costs more than the encoding itself. LZ4 (Parquet's LZ4_RAW): on bench/bench_archive.py's 50 M
# words 24 % less encoding time than zstd at its fast level -1 (samples table 0.50 -> 0.38 s,
# wide tables 0.17 -> 0.13 s a 5 M-word pass) for a 5.7 % larger archive (655 -> 693 MB; the
# demo's 7.91 -> 8.07 MB): after the delta and byte-stream-split encodings a codec has little
# left to find (issue 17)
_STATS = ["time", "t_grr_s", "frame", "byte_offset", "cycle", "t_event_grr_s"]


#: a file whose first row group holds fewer rows than this is written without compression: a
#: tiny pass's pages are too small for zstd to gain on, and a zstd context per column chunk cost
#: most of the per-pass overhead (issue 17: ~0.7 ms of a 31-column wide table's 1.1 ms)
SMALL_FILE_ROWS = 4096


def _compression(rows: int | None = None) -> dict:
    if rows is not None and rows < SMALL_FILE_ROWS:
        return dict(compression="none")
    return dict(compression="lz4")


def _writer_props(rows: int | None = None) -> dict:
    return dict(
        **_compression(rows),
        use_dictionary=["id_octal", "name", "source", "pass_id", "station", "kind", "file"],
        column_encoding={"value": "BYTE_STREAM_SPLIT", "t_grr_s": "BYTE_STREAM_SPLIT",
                         "time": "DELTA_BINARY_PACKED", "receipt_time": "DELTA_BINARY_PACKED",
                         "frame": "DELTA_BINARY_PACKED", "byte_offset": "DELTA_BINARY_PACKED"},
        write_statistics=_STATS,
    )


def _columns_meta(schema: pa.Schema) -> dict:
    return {f.name: {"unit": f.metadata[b"unit"].decode(), "description": f.metadata[b"description"].decode()}
            for f in schema}


# Per-pass overhead (issue 17: ~18 ms and 9 files a pass): what every pass's writers build from the
# dictionary alone (schemas, unit maps, the dense code tables) is built once per dictionary.
_CACHE: dict[tuple, object] = {}
_CACHE_MAX = 64


def _cached(key: tuple, make):
    v = _CACHE.get(key)
    if v is None:
        if len(_CACHE) >= _CACHE_MAX:
            _CACHE.clear()
        v = _CACHE[key] = make()
    return v


def _sample_tables(d: Dictionary) -> tuple:
    """(units, dense code table, names, octal codes, columns meta as JSON) of the long table, per dictionary."""
    def make():
        dense = np.full(4096, len(d), np.int32)
        for k, m in enumerate(d):
            dense[m.id_code] = k
        dense.setflags(write=False)
        return ({m.name: m.unit for m in d}, dense, pa.array([m.name for m in d] + [""]),
                pa.array([m.id_octal for m in d] + ["????"]), json.dumps(_columns_meta(SAMPLE_SCHEMA)))
    return _cached(("samples", d.sha256, d.name), make)


#: write buffer of the archive's Parquet files: Arrow's file stream is unbuffered, and a small
#: wide table made ~80 write and ~40 lseek calls (issue 17, per-pass overhead); 1 MiB holds a
#: small pass's file whole, so it is written in one call
_BUFFER_BYTES = 1 << 20


class _BufferedWriter:
    """A ``pq.ParquetWriter`` on a buffered stream over ``tmp``; :meth:`close` closes both."""

    def __init__(self, tmp: Path, schema: pa.Schema, **props):
        self._f = pa.BufferedOutputStream(pa.OSFile(str(tmp), "wb"), buffer_size=_BUFFER_BYTES)
        try:
            self._w = pq.ParquetWriter(self._f, schema, **props)
        except BaseException:
            self._f.close()
            raise

    def write_table(self, table: pa.Table, **kw) -> None:
        self._w.write_table(table, **kw)

    def close(self) -> None:
        try:
            self._w.close()
        finally:
            self._f.close()


#: below this many rows the samples table's code columns take NumPy (a small decode loads no kernel)
_COMPILED_MIN_ROWS = 1 << 16


@njit(cache=True, nogil=True)
def _in_order_kernel(t):  # pragma: no cover - compiled
    for k in range(1, t.size):
        if t[k] < t[k - 1]:
            return False
    return True


@njit(cache=True, nogil=True)
def _dense_kernel(ids, dense, counts, out):  # pragma: no cover - compiled
    """``out[k] = dense[ids[k]]`` and ``counts[ids[k]] += 1``; returns the first position whose
    code is past the tables (the caller raises), or -1."""
    m = dense.size
    for k in range(ids.size):
        c = ids[k]
        if c >= m:
            return k
        counts[c] += 1
        out[k] = dense[c]
    return -1


def _in_order(t: np.ndarray) -> bool:
    """Whether the times never go back (a walk that stops at the first that does, no temporaries)."""
    if t.size < 2:
        return True
    if t.size < _COMPILED_MIN_ROWS:
        return bool(np.all(t[1:] >= t[:-1]))
    return bool(_in_order_kernel(t))


def _dense_codes(ids: np.ndarray, dense: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Each code's index in the dense table (int32), the codes counted into ``counts`` (4096 int64),
    in one walk (issue 17: a cast for bincount, the count and the gather were three passes)."""
    if ids.size < _COMPILED_MIN_ROWS or ids.dtype != np.uint16:
        out = dense[ids]  # first: a code past the table is an IndexError here as in the walk
        counts += np.bincount(ids, minlength=4096)
        return out
    out = np.empty(ids.size, np.int32)
    bad = _dense_kernel(ids, dense, counts, out)
    if bad >= 0:
        # as the NumPy path: a code past the 12 bits cannot be counted; the counts already taken
        # stay (the pass is failing anyway)
        raise IndexError(f"identification code {int(ids[bad])} at row {bad} is past the 12-bit codes")
    return out


class SamplesWriter:
    """Stream one pass's samples to ``samples/mission=M/station=S/<pass_id>.parquet``.

    With ``duplicates=True`` the file is ``duplicates/...`` instead: the pass's losing copies of
    words another pass also received (samples/ keeps the other copy), so that a pass's received
    words are its samples/ file and its duplicates/ file together. Batches arrive in file order, which is
    time order except where frames arrived out of order; each row group is sorted by time, and the
    file is rewritten sorted if batches overlap.
    """

    def __init__(self, root: Path, mission: str, info, dictionary: Dictionary, row_group_rows: int = 1 << 20,
                 stem: str | None = None, *, station: str | None = None, pass_id: str | None = None,
                 duplicates: bool = False):
        # mission, station and pass id are checked names (lvdc.telemetry.names) by the time they get here
        station = station or info.station
        self.pass_id = pass_id or info.pass_id
        base = SAMPLE_SCHEMA
        self.dir = root / ("duplicates" if duplicates else "samples") / f"mission={mission}" / f"station={station}"
        stem = stem or self.pass_id
        self.path = self.dir / f"{stem}.parquet"
        self.tmp = temporary_name(self.path)
        self.d = dictionary
        self.info = info
        # the long table's value column has one unit per quantity; dictionary-encoded columns index a
        # dense table: codes in the dictionary, then "unknown"
        units, self._dense, self._names, self._octal, meta = _sample_tables(dictionary)
        self.schema = base.with_metadata(_kv(dictionary, meta, {"pass": self.pass_id, "station": station,
                                                               "units": units}))
        self._w = None  # opened at the first rows: a pass with none (most duplicates/ files) costs no file
        self.rows = 0
        self._last_t = None
        self.sorted = True
        self._pass = pa.array([self.pass_id])
        self.row_group_rows = row_group_rows
        self.counts = np.zeros(4096, np.int64)
        self._zeros = np.zeros(0, np.int32)

    def write(self, s: SampleBatch, source: str = "realtime", *, receipt_ns: np.ndarray | None = None,
              receipt_known: np.ndarray | None = None) -> None:
        """``receipt_ns`` defaults to the batch's own (the decoder's ``receipt_ns``, else its
        ``time_ns``: a real-time word is received as it is taken); ``receipt_known`` masks the
        receipts that are unknown (null)."""
        n = len(s)
        if not n:
            return
        t = s.time_ns
        if receipt_ns is None:
            receipt_ns = s.receipt_ns
        order = None if _in_order(t) else np.argsort(t, kind="stable")

        def o(a: np.ndarray) -> np.ndarray:
            return a if order is None else a[order]

        t = o(t)
        if self._last_t is not None and t[0] < self._last_t:
            self.sorted = False
        self._last_t = int(t[-1])
        dense = pa.array(_dense_codes(o(s.id_code), self._dense, self.counts))
        if self._zeros.size < n:  # the constant columns' indices: one zero buffer a pass, not one a batch
            self._zeros = np.zeros(max(n, 2 * self._zeros.size), np.int32)
        zeros = pa.array(self._zeros[:n])
        mask = None if receipt_known is None else ~o(receipt_known)
        cols = [
            pa.array(t, _TS),
            pa.array(o(np.asarray(receipt_ns, np.int64)), _TS, mask=mask),
            pa.array(o(s.t_grr_s)),
            pa.DictionaryArray.from_arrays(dense, self._octal),
            pa.DictionaryArray.from_arrays(dense, self._names),
            pa.array(o(s.value)),
            pa.array(o(s.data_bits)),
            pa.DictionaryArray.from_arrays(zeros, pa.array([source])),
            pa.DictionaryArray.from_arrays(zeros, self._pass),
            pa.array(o(s.quality)),
            pa.array(o(s.frame)),
            pa.array(o(s.byte_offset)),
        ]
        if self._w is None:
            self.dir.mkdir(parents=True, exist_ok=True)
            props = _writer_props(n)
            props["use_dictionary"] = [c for c in props["use_dictionary"] if c in self.schema.names]
            # every row group is sorted by time (and the file is rewritten sorted if batches overlap)
            props["sorting_columns"] = [pq.SortingColumn(0)]
            self._w = _BufferedWriter(self.tmp, self.schema, **props)
        self._w.write_table(pa.Table.from_arrays(cols, schema=self.schema), row_group_size=self.row_group_rows)
        self.rows += n

    def close(self) -> Path | None:
        if self._w is None:
            return None
        self._w.close()
        if not self.sorted:  # rare: frames out of order across batches; a pass fits in memory then
            table = pq.read_table(self.tmp).sort_by("time")
            pq.write_table(table, self.tmp, **_writer_props(), sorting_columns=[pq.SortingColumn(0)])
        return commit_file(self.tmp, self.path)

    def abort(self) -> None:
        """Close and remove the unfinished file (the decode failed)."""
        try:
            if self._w is not None:
                self._w.close()
        except (OSError, pa.ArrowException):
            pass
        self.tmp.unlink(missing_ok=True)


@njit(cache=True, nogil=True)
def _assign_rows(ids, cyc, group_of, col_base, col_of, stamp, g_row, g_cur, g_started):  # pragma: no cover - compiled
    """Row of each sample within its group's wide table (-1: in no group), continuing the state of
    the batches before (``stamp[base + col]``: the last row holding that quantity; ``g_row``: the
    group's open row; ``g_cur``: its telemetry cycle).

    A new row starts where a quantity repeats or a telemetry cycle begins. Sequential by nature (a
    row ends where its own content says), so compiled rather than looped in Python; one walk over
    the batch for every group at once (issue 17: a walk per group, and the split before it, were
    most of the wide tables' cost)."""
    n = ids.size
    rows = np.empty(n, np.int64)
    flat = np.empty(n, np.int64)
    for k in range(n):
        g = group_of[ids[k]]
        if g < 0:
            rows[k] = -1
            flat[k] = -1
            continue
        f = col_base[g] + col_of[ids[k]]
        if not g_started[g]:
            g_started[g] = True
            g_cur[g] = cyc[k]
        elif stamp[f] == g_row[g] or cyc[k] != g_cur[g]:
            g_row[g] += 1
            g_cur[g] = cyc[k]
        stamp[f] = g_row[g]
        rows[k] = g_row[g]
        flat[k] = f
    return rows, flat


@njit(cache=True, nogil=True)
def _fill_rows(group_of, ids, rows, flat, val, t, tg, cyc, lo, hi, col_base, n_cols, cell0, row0,
               v, tt, tgg, valid, count, first_cyc, first_t, first_tg, seen):  # pragma: no cover - compiled
    """Scatter samples into their groups' rows ``lo[g] <= row < hi[g]``: value, time, mission time
    and validity grids (column ``c`` of group ``g`` at ``cell0[g] + c * (hi - lo)``), per-column
    counts and each row's first sample. Returns the mask of the samples in rows at or past ``hi``:
    the open rows, carried on."""
    n = ids.size
    later = np.zeros(n, np.bool_)
    for k in range(n):
        f = flat[k]
        if f < 0:
            continue
        g = group_of[ids[k]]
        r = rows[k]
        if r >= hi[g]:
            later[k] = True
            continue
        i = r - lo[g]
        nr = hi[g] - lo[g]
        c = f - col_base[g]
        cell = cell0[g] + c * nr + i
        v[cell] = val[k]
        tt[cell] = t[k]
        tgg[cell] = tg[k]
        valid[cell] = True
        count[f] += 1
        j = row0[g] + i
        if not seen[j]:
            seen[j] = True
            first_cyc[j] = cyc[k]
            first_t[j] = t[k]
            first_tg[j] = tg[k]
    return later


#: a group's wide table of a pass that ends with fewer rows than this is not a file of its own: its
#: rows go to the station's ``SMALL_PASSES_FILE`` of the group, with every other such pass's
#: (issue 17: a file per group and pass made 8 of a tiny pass's 9 files, and each of them cost
#: 1.5-1.8 ms to write whatever its size). At this size a group's file is worth its overhead, and
#: the rows a pass hands over stay small: 4,096 rows of the widest group (31 quantities) are 3 MB
SMALL_PASS_ROWS = 4096

#: the file of a station's small passes in each group's folder. It cannot be a pass's file: a
#: pass id is a safe name (lvdc.telemetry.names), which starts with a letter or digit. Not a
#: leading "_" or ".": pyarrow's datasets (and pandas' read_parquet of a folder) skip such files
#: without a word, so a reader of ``groups/<group>/`` would silently miss every small pass
SMALL_PASSES_FILE = "@small_passes.parquet"

#: a pass whose small groups' rows take more than this many bytes puts them in a temporary file of
#: the archive's staging folder until the station's file is written, so that what a build holds in
#: memory for its small passes is at most this much a pass (64 kB: a tiny pass of the bench holds
#: 19 kB; a pass just under SMALL_PASS_ROWS in every group, 13 MB, is spilled)
SPILL_BYTES = 1 << 16


class WideRows:
    """Rows of one group's wide table, as NumPy columns: ``pass_ids[pass_of[r]]`` is row ``r``'s
    pass; ``v``, ``tt``, ``tgg`` (value, time in ns, mission time in s) and ``valid`` are
    ``(quantities, rows)`` grids."""

    __slots__ = ("pass_ids", "pass_of", "row", "cycle", "row_time", "row_t_grr_s", "v", "tt", "tgg", "valid")

    def __init__(self, pass_ids, pass_of, row, cycle, row_time, row_t_grr_s, v, tt, tgg, valid):
        self.pass_ids, self.pass_of = pass_ids, pass_of
        self.row, self.cycle, self.row_time, self.row_t_grr_s = row, cycle, row_time, row_t_grr_s
        self.v, self.tt, self.tgg, self.valid = v, tt, tgg, valid

    def __len__(self) -> int:
        return self.row.size

    @property
    def nbytes(self) -> int:
        return sum(getattr(self, k).nbytes for k in self.__slots__[1:])

    def copy(self) -> "WideRows":
        """The same rows in arrays of their own (not views of the batch grids they were cut from,
        which hold every group's rows)."""
        return WideRows(self.pass_ids, *(getattr(self, k).copy() for k in self.__slots__[1:]))

    @staticmethod
    def concat(parts: list["WideRows"]) -> "WideRows":
        """The rows of ``parts`` one after the other (a pass's parts in row order; passes in the
        order given). Parts of one pass share its ``pass_ids`` list (:meth:`WideWriter._emit`)."""
        if len(parts) == 1:
            return parts[0]
        pass_ids, base = _joined_pass_ids(parts)
        cat = np.concatenate
        cols = [[getattr(p, k) for p in parts] for k in WideRows.__slots__[1:]]
        pass_of = cat(cols[0]) + np.repeat(np.array(base, np.int32), [a.size for a in cols[0]])
        return WideRows(pass_ids, pass_of, *(cat(c) for c in cols[1:5]), *(cat(c, axis=1) for c in cols[5:]))

    def table(self, schema: pa.Schema) -> pa.Table:
        """The rows as a table of the group's ``schema`` (:meth:`WideWriter._group_schema`)."""
        nr, n_q = len(self), self.v.shape[0]
        bits = np.packbits(self.valid, axis=1, bitorder="little") if n_q else None  # Arrow's bitmaps: LSB first
        nulls = (nr - np.count_nonzero(self.valid, axis=1)).tolist()
        f64 = pa.float64()
        pid = pa.DictionaryArray.from_arrays(pa.array(self.pass_of.astype(np.int32, copy=False)),
                                             pa.array(self.pass_ids, pa.string()))
        arrays = [pa.array(self.row), pid, pa.array(self.cycle), pa.array(self.row_time, _TS),
                  pa.array(self.row_t_grr_s)]
        for k in range(n_q):
            # one validity bitmap per quantity, shared by its three columns (issue 17, per-pass overhead)
            valid = None if nulls[k] == 0 else pa.py_buffer(bits[k])
            arrays += [pa.Array.from_buffers(f64, nr, [valid, pa.py_buffer(self.v[k])], nulls[k]),
                       pa.Array.from_buffers(_TS, nr, [valid, pa.py_buffer(self.tt[k])], nulls[k]),
                       pa.Array.from_buffers(f64, nr, [valid, pa.py_buffer(self.tgg[k])], nulls[k])]
        return pa.Table.from_arrays(arrays, schema=schema)


def _joined_pass_ids(parts: list) -> tuple[list[str], list[int]]:
    """The pass ids of ``parts`` (:class:`WideRows` or :class:`_SpilledRows`) one after the other,
    and where each part's ids start in them: parts of one pass share its ``pass_ids`` list."""
    pass_ids: list[str] = []
    base, last, n = [], None, 0
    for p in parts:
        if p.pass_ids is not last:  # a new pass (or passes): its ids after those so far
            n, last = len(pass_ids), p.pass_ids
            pass_ids += p.pass_ids
        base.append(n)
    return pass_ids, base


class _SpilledRows:
    """A :class:`WideRows` written to a temporary file (:data:`SPILL_BYTES`): its pass ids, and
    where its arrays are (NumPy's own format, no pickle; :meth:`load` reads them back)."""

    __slots__ = ("pass_ids", "path", "offset", "rows")

    def __init__(self, pass_ids: list[str], path: Path, offset: int, rows: int):
        self.pass_ids, self.path, self.offset, self.rows = pass_ids, path, offset, rows

    def __len__(self) -> int:
        return self.rows

    def load(self) -> WideRows:
        with open(self.path, "rb") as f:
            f.seek(self.offset)
            return WideRows(self.pass_ids, *(np.lib.format.read_array(f, allow_pickle=False)
                                             for _ in WideRows.__slots__[1:]))


def _spill(small: dict[str, list[WideRows]], near: Path) -> dict[str, list[_SpilledRows]]:
    """Write every part of ``small`` to one temporary file beside ``near`` (lvdc._files.temporary_name,
    hidden; the staging folder it is in goes away whole if the build fails)."""
    near.parent.mkdir(parents=True, exist_ok=True)
    path = temporary_name(near)
    out: dict[str, list[_SpilledRows]] = {}
    with open(path, "xb") as f:
        for group, parts in small.items():
            for p in parts:
                out.setdefault(group, []).append(_SpilledRows(p.pass_ids, path, f.tell(), len(p)))
                for k in WideRows.__slots__[1:]:
                    np.lib.format.write_array(f, np.ascontiguousarray(getattr(p, k)), allow_pickle=False)
    return out


class _GroupTables:
    """What every wide table of a dictionary shares (groups, code tables, schemas): made once per
    dictionary, not per pass (issue 17, per-pass overhead)."""

    def __init__(self, d: Dictionary):
        self.d = d
        self.groups: dict[str, list] = {}
        for m in d:
            self.groups.setdefault(m.group, []).append(m)
        self.group_names = list(self.groups)
        # int8 group numbers: a stable argsort of them is a radix sort, one pass
        self.group_of = np.full(4096, -1, np.int8)
        self.col_of = np.full(4096, -1, np.int64)
        for gi, g in enumerate(self.group_names):
            for ci, m in enumerate(self.groups[g]):
                self.group_of[m.id_code] = gi
                self.col_of[m.id_code] = ci
        for a in (self.group_of, self.col_of):
            a.setflags(write=False)
        self.btc = d["BTC"].id_code if "BTC" in d else -1
        self.n_cols = np.array([len(self.groups[g]) for g in self.group_names], np.int64)
        self.col_base = np.concatenate(([0], np.cumsum(self.n_cols)[:-1])).astype(np.int64)
        self.schemas = [self._make_schema(g) for g in self.group_names]

    def _make_schema(self, group: str) -> tuple[pa.Schema, str, dict]:
        """The wide table's schema of ``group`` (no file metadata), its columns' units and
        descriptions (JSON) and its columns' encodings."""
        fields = [_field("row", pa.int64(), "", "row number within the pass; a row is a run of distinct "
                         "quantities of the group (a new row where one repeats or a cycle begins)"),
                  _field("pass_id", _STR, "", "station pass the row was taken from (a station's small passes "
                         f"share one file, {SMALL_PASSES_FILE}: docs/archive.md)"),
                  _field("cycle", pa.int64(), "", "telemetry cycle within the pass (from BTC words)"),
                  _field("row_time", _TS, "ns UTC", "sample time of the row's first value (for ordering only: "
                         "each value's own time is in its <name>_time column)"),
                  _field("row_t_grr_s", pa.float64(), "s", "mission time of the row's first value")]
        for m in self.groups[group]:
            fields += [_field(m.name, pa.float64(), m.unit, m.description),
                       _field(f"{m.name}_time", _TS, "ns UTC", f"sample time of {m.name} in this row"),
                       _field(f"{m.name}_t_grr_s", pa.float64(), "s", f"mission time of {m.name} in this row")]
        schema = pa.schema(fields)
        # floats byte-stream-split, times and counters delta-coded: half the size of plain zstd
        # for these columns, and faster to write (bench/bench_archive.py); the pass id a dictionary
        enc = {f.name: "BYTE_STREAM_SPLIT" if pa.types.is_floating(f.type) else "DELTA_BINARY_PACKED"
               for f in schema if f.name != "pass_id"}
        return schema, json.dumps(_columns_meta(schema)), enc

    def file_schema(self, gi: int, extra: dict) -> pa.Schema:
        base, meta, _ = self.schemas[gi]
        return base.with_metadata(_kv(self.d, meta, {"group": self.group_names[gi], **extra}))

    def open(self, path: Path, gi: int, schema: pa.Schema, rows: int | None) -> tuple[_BufferedWriter, Path]:
        """A writer of group ``gi``'s table on a temporary name for ``path`` (its first row group
        ``rows`` rows: :func:`_compression`); ``(writer, temporary path)``."""
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = temporary_name(path)
        w = _BufferedWriter(tmp, schema, **_compression(rows), column_encoding=self.schemas[gi][2],
                            use_dictionary=["pass_id"],
                            write_statistics=["row", "pass_id", "cycle", "row_time", "row_t_grr_s"])
        return w, tmp


def _group_tables(d: Dictionary) -> _GroupTables:
    return _cached(("groups", d.sha256, d.name), lambda: _GroupTables(d))


def _group_path(root: Path, group: str, mission: str, station: str, name: str) -> Path:
    return root / "groups" / group / f"mission={mission}" / f"station={station}" / name


class WideWriter:
    """One wide table per measurement group and pass, in which every value sits at its own time.

    ``groups/<group>/mission=M/station=S/<pass_id>.parquet``. The group's samples, in time order,
    are cut into rows: a row is a run of distinct quantities of the group, and a new row starts
    where a quantity repeats or a telemetry cycle begins (at each BTC word, AS-206RAM; words before
    a pass's first BTC are cycle 0). Each quantity ``Q`` has three columns: ``Q`` (its value),
    ``Q_time`` and ``Q_t_grr_s`` (that value's own sample time); a quantity not in a row is null in
    all three. ``row_time`` / ``row_t_grr_s`` are the time of the row's first value, for ordering
    and joining only: no value is stored at a time other than its own, and every real-time sample
    of a known quantity is in its group's table exactly once. ``pass_id`` names the row's pass.

    Rows are buffered per group and written in row groups of at least :attr:`ROW_GROUP_ROWS`; the
    open row of each group is carried to the next batch. With ``hand_over_small``, a group that
    ends the pass with fewer than :data:`SMALL_PASS_ROWS` rows gets no file: :meth:`close` leaves
    its rows in :attr:`small` (group name -> list of :class:`WideRows`, in row order) for the
    station's :class:`SmallPassesWriter`.
    """

    ROW_GROUP_ROWS = 1 << 17

    def __init__(self, root: Path, mission: str, info, dictionary: Dictionary, *, station: str | None = None,
                 pass_id: str | None = None, hand_over_small: bool = False):
        self.root, self.mission, self.info, self.d = root, mission, info, dictionary
        self.station = station or info.station
        self.pass_id = pass_id or info.pass_id
        self.hand_over_small = hand_over_small
        self.g = g = _group_tables(dictionary)
        self.group_names, self.group_of, self.col_of, self.btc = g.group_names, g.group_of, g.col_of, g.btc
        self.n_cols, self.col_base = g.n_cols, g.col_base
        n_groups = len(self.group_names)
        self._cycle = 0
        # the rows' state across batches (_assign_rows): each group's open row and its cycle, and
        # the last row of every quantity; rows below _emitted are written, the open one is carried
        self._stamp = np.full(int(self.n_cols.sum()), -1, np.int64)
        self._g_row = np.zeros(n_groups, np.int64)
        self._g_cur = np.zeros(n_groups, np.int64)
        self._g_started = np.zeros(n_groups, bool)
        self._emitted = np.zeros(n_groups, np.int64)
        self._carry: tuple | None = None  # (ids, rows, flat, val, t, tg, cyc) of the open rows' samples
        self._writers: dict[int, tuple] = {}  # group index -> (writer, tmp, path, schema)
        self._pending: dict[int, list[WideRows]] = {}  # group index -> rows not yet written
        self._pending_rows = np.zeros(n_groups, np.int64)
        self._pids = [self.pass_id]  # every part's pass_ids: one list, so WideRows.concat knows the pass
        self.small: dict[str, list[WideRows]] = {}

    def add(self, s: SampleBatch) -> None:
        if not len(s):
            return
        t = s.time_ns
        if t.size < 2 or bool(np.all(t[1:] >= t[:-1])):
            ids, val, tg = s.id_code, s.value, s.t_grr_s
        else:
            order = np.argsort(t, kind="stable")
            ids, val, t, tg = s.id_code[order], s.value[order], t[order], s.t_grr_s[order]
        cyc = self._cycle + np.cumsum(ids == self.btc, dtype=np.int64)
        self._cycle = int(cyc[-1])
        rows, flat = _assign_rows(ids, cyc, self.group_of, self.col_base, self.col_of, self._stamp, self._g_row,
                                  self._g_cur, self._g_started)
        self._emit((ids, rows, flat, val, t, tg, cyc), final=False)

    def _emit(self, new: tuple, final: bool) -> None:
        """Take the rows the samples so far complete (all of them if ``final``), every group at
        once; the samples of the groups' open rows are carried to the next batch."""
        parts = new if self._carry is None else tuple(np.concatenate(p) for p in zip(self._carry, new))
        self._carry = None
        ids, rows, flat, val, t, tg, cyc = parts
        lo = self._emitted
        hi = np.where(self._g_started, self._g_row + (1 if final else 0), 0)
        n_rows = hi - lo
        if not n_rows.any():  # every sample so far is in an open row
            keep = flat >= 0
            self._carry = tuple(p[keep] for p in parts) if keep.any() else None
            return
        cells = self.n_cols * n_rows
        cell0 = np.concatenate(([0], np.cumsum(cells)[:-1]))
        row0 = np.concatenate(([0], np.cumsum(n_rows)[:-1]))
        total, total_rows = int(cells.sum()), int(n_rows.sum())
        v, tgg = np.zeros(total), np.zeros(total)
        tt = np.zeros(total, np.int64)
        valid = np.zeros(total, bool)
        count = np.zeros(self._stamp.size, np.int64)
        first_cyc, first_t = np.zeros(total_rows, np.int64), np.zeros(total_rows, np.int64)
        first_tg, seen = np.zeros(total_rows), np.zeros(total_rows, bool)
        later = _fill_rows(self.group_of, ids, rows, flat, val, t, tg, cyc, lo, hi, self.col_base, self.n_cols,
                           cell0, row0, v, tt, tgg, valid, count, first_cyc, first_t, first_tg, seen)
        if later.any():
            self._carry = tuple(p[later] for p in parts)
        self._emitted = hi
        pids = self._pids
        for gi in np.flatnonzero(n_rows).tolist():
            nr, r_lo, c0, j0, nq = int(n_rows[gi]), int(lo[gi]), int(cell0[gi]), int(row0[gi]), int(self.n_cols[gi])
            grid = slice(c0, c0 + nq * nr)
            rows_of = slice(j0, j0 + nr)
            self._pending.setdefault(gi, []).append(WideRows(
                pids, np.zeros(nr, np.int32), np.arange(r_lo, r_lo + nr, dtype=np.int64), first_cyc[rows_of],
                first_t[rows_of], first_tg[rows_of], v[grid].reshape(nq, nr), tt[grid].reshape(nq, nr),
                tgg[grid].reshape(nq, nr), valid[grid].reshape(nq, nr)))
            self._pending_rows[gi] += nr
            if self._pending_rows[gi] >= self.ROW_GROUP_ROWS:  # row groups of >= 128 k rows
                self._flush(gi)

    def _flush(self, gi: int) -> None:
        pend = self._pending.pop(gi, [])
        self._pending_rows[gi] = 0
        if not pend:
            return
        if gi not in self._writers:
            path = _group_path(self.root, self.group_names[gi], self.mission, self.station, f"{self.pass_id}.parquet")
            schema = self.g.file_schema(gi, {"pass": self.pass_id, "station": self.station})
            w, tmp = self.g.open(path, gi, schema, sum(len(p) for p in pend))
            self._writers[gi] = (w, tmp, path, schema)
        w, _, _, schema = self._writers[gi]
        # a table per batch, concatenated by Arrow without a copy
        w.write_table(pa.concat_tables([p.table(schema) for p in pend]) if len(pend) > 1 else pend[0].table(schema))

    def close(self) -> list[Path]:
        """Finish the pass: the paths of the files written (and :attr:`small`, see the class)."""
        empty = (np.empty(0, np.uint16), *(np.empty(0, np.int64),) * 2, np.empty(0), np.empty(0, np.int64),
                 np.empty(0), np.empty(0, np.int64))
        self._emit(empty, final=True)
        out = []
        groups = sorted(set(self._writers) | set(self._pending))  # a file opens at its first flush
        small = {gi for gi in groups if self.hand_over_small and gi not in self._writers
                 and self._pending_rows[gi] < SMALL_PASS_ROWS}
        # the rows handed over are views of the batches' grids; copied only if those hold a large
        # group's rows too (a tiny pass's are all small: no copy, issue 17)
        copy = len(small) < len(groups)
        for gi in groups:
            if gi in small:
                self.small[self.group_names[gi]] = self._pending.pop(gi)
                continue
            self._flush(gi)
            w, tmp, path, _ = self._writers[gi]
            w.close()
            out.append(commit_file(tmp, path))
        if sum(p.nbytes for parts in self.small.values() for p in parts) > SPILL_BYTES:
            self.small = _spill(self.small, self.root / "groups" / f"{self.pass_id}.small")
        elif copy:
            self.small = {g: [p.copy() for p in parts] for g, parts in self.small.items()}
        return out

    def abort(self) -> None:
        for w, tmp, _, _ in self._writers.values():
            try:
                w.close()
            except (OSError, pa.ArrowException):
                pass
            tmp.unlink(missing_ok=True)


class SmallPassesWriter:
    """The wide tables of a station's small passes (:data:`SMALL_PASS_ROWS`), one file per group:
    ``groups/<group>/mission=M/station=S/@small_passes.parquet``. Passes are added in the order
    their rows are to be written (acquisition order: the build sorts them, so the file does not
    depend on the worker count or the order passes finish); a pass's rows stay in row order."""

    ROW_GROUP_ROWS = WideWriter.ROW_GROUP_ROWS

    def __init__(self, root: Path, mission: str, station: str, dictionary: Dictionary):
        self.root, self.mission, self.station = root, mission, station
        self.g = _group_tables(dictionary)
        self._parts: dict[str, list[WideRows]] = {}

    def add(self, small: dict[str, list]) -> None:
        """One pass's small groups (:attr:`WideWriter.small`)."""
        for group, rows in small.items():
            self._parts.setdefault(group, []).extend(rows)

    def close(self) -> list[Path]:
        """Write the files; a group's rows are read back (if spilled) and written a row group of
        :attr:`ROW_GROUP_ROWS` at a time, so memory stays bounded."""
        out = []
        spilled = {p.path for parts in self._parts.values() for p in parts if isinstance(p, _SpilledRows)}
        for gi, group in enumerate(self.g.group_names):
            parts = self._parts.pop(group, None)
            if parts:
                out.append(self._write_group(gi, group, parts))
        for path in sorted(spilled):
            path.unlink()
        return out

    def _write_group(self, gi: int, group: str, parts: list) -> Path:
        pass_ids = _joined_pass_ids(parts)[0]
        path = _group_path(self.root, group, self.mission, self.station, SMALL_PASSES_FILE)
        schema = self.g.file_schema(gi, {"station": self.station, "passes": pass_ids})
        # compressed whatever its size: SMALL_FILE_ROWS is for a pass's own file, and this
        # one holds many passes (LZ4: the demo's are 18 % smaller than uncompressed, 2.36 against 2.87 MB)
        w, tmp = self.g.open(path, gi, schema, None)
        try:
            todo, n = [], 0
            for k, p in enumerate(parts):
                todo.append(p.load() if isinstance(p, _SpilledRows) else p)
                n += len(p)
                parts[k] = None  # freed as written
                if n >= self.ROW_GROUP_ROWS or k == len(parts) - 1:
                    rows = WideRows.concat(todo)
                    # each table's pass_id dictionary holds its own passes (a dictionary a row group)
                    w.write_table(rows.table(schema), row_group_size=self.ROW_GROUP_ROWS)
                    todo, n = [], 0
        finally:
            w.close()
        return commit_file(tmp, path)


_QUARANTINE_COLUMNS = json.dumps(_columns_meta(QUARANTINE_SCHEMA))


class QuarantineWriter:
    """Stream one pass's quarantined words (docs/dev/trust.md, section 3) to
    ``quarantine/mission=M/station=S/<pass_id>.parquet``: their 5 bytes, offset, frame, slot and
    reason. No file when the pass quarantined nothing."""

    def __init__(self, root: Path, mission: str, station: str, pass_id: str, file: str, dictionary: Dictionary):
        self.path = root / "quarantine" / f"mission={mission}" / f"station={station}" / f"{pass_id}.parquet"
        self.schema = QUARANTINE_SCHEMA.with_metadata(_kv(dictionary, _QUARANTINE_COLUMNS,
                                                          {"pass": pass_id, "station": station}))
        self.pass_id, self.file = pass_id, file
        self._w = None
        self.tmp = None
        self.rows = 0

    def write(self, q) -> None:
        """Append one batch's :class:`lvdc.decoders.station.Quarantine` rows."""
        off = q.byte_offset
        n = off.size
        if not n:
            return
        if self._w is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.tmp = temporary_name(self.path)
            self._w = _BufferedWriter(self.tmp, self.schema, **_compression(n),
                                      use_dictionary=["pass_id", "file", "reason"])
        raw = pa.FixedSizeBinaryArray.from_buffers(pa.binary(5), n, [None, pa.py_buffer(np.ascontiguousarray(q.raw))])
        rx = q.receipt_ns
        zeros = pa.array(np.zeros(n, np.int32))
        reason = q.reason.astype(str)
        cols = [
            pa.array(rx, _TS, mask=rx == -1),
            pa.DictionaryArray.from_arrays(zeros, pa.array([self.pass_id])),
            pa.DictionaryArray.from_arrays(zeros, pa.array([self.file])),
            pa.array(off),
            pa.array(q.frame.astype(np.int64)),
            pa.array(q.slot.astype(np.int64)),
            raw,
            pa.array(reason).dictionary_encode(),
        ]
        self._w.write_table(pa.Table.from_arrays(cols, schema=self.schema))
        self.rows += n

    def close(self) -> Path | None:
        if self._w is None:
            return None
        self._w.close()
        return commit_file(self.tmp, self.path)

    def abort(self) -> None:
        if self._w is not None:
            try:
                self._w.close()
            except (OSError, pa.ArrowException):
                pass
            self.tmp.unlink(missing_ok=True)


def _string_column(parts: list[np.ndarray]) -> tuple[np.ndarray, list[str]]:
    """Dictionary-encode string parts: (int32 indices over all parts, dictionary). A part that holds
    one value throughout (most event chunks: one pass, one kind) is encoded without a sort."""
    values: dict[str, int] = {}
    idx = []
    for a in parts:
        a = np.asarray(a)
        if a.size and (a == a[0]).all():
            idx.append(np.full(a.size, values.setdefault(str(a[0]), len(values)), np.int32))
        elif a.size:
            u, inv = np.unique(a.astype(str), return_inverse=True)
            idx.append(np.array([values.setdefault(str(v), len(values)) for v in u], np.int32)[inv])
    return (np.concatenate(idx) if idx else np.empty(0, np.int32)), list(values)


@njit(cache=True, nogil=True)
def _octal_fill(codes, offsets, data):  # pragma: no cover - compiled
    """Each code's octal digits right-aligned in its bytes ``offsets[i]:offsets[i + 1]``, zeros
    before them, a minus sign first for a negative code (``str.zfill``'s layout)."""
    for i in range(codes.size):
        c = codes[i]
        a, b = offsets[i], offsets[i + 1]
        if c < 0:
            data[a] = 45  # "-"
            a += 1
            c = -c
        for k in range(b - 1, a - 1, -1):
            data[k] = 48 + (c & 7)
            c >>= 3


def _octal9(codes: np.ndarray) -> pa.Array:
    """Codes as 9-digit octal strings (a 26-bit data field is at most 9 octal digits); a negative
    code (a time base's signed value) as ``str.zfill`` writes it: a minus sign, then zeros to 9
    characters.

    Written as bytes and offsets by one compiled pass, not a Python string per row: the signed values
    of a 50 M-word archive's time-base events went through ``np.char`` one by one, 0.43 s of the
    0.56 s its events table took, on one core after the passes (issue 17). Codes of more than 9
    digits take ``np.char``."""
    codes = np.ascontiguousarray(codes, np.int64)
    n = codes.size
    if n and (codes.min() <= -(8**9) or codes.max() >= 8**9):
        return pa.array(np.char.zfill(np.char.mod("%o", codes), 9), pa.string())
    offsets = np.zeros(n + 1, np.int32)
    np.cumsum(np.where(codes <= -(8**8), 10, 9), out=offsets[1:])  # "-" and 9 digits: 10 bytes
    data = np.empty(int(offsets[-1]), np.uint8)
    _octal_fill(codes, offsets, data)
    return pa.StringArray.from_buffers(n, pa.py_buffer(offsets), pa.py_buffer(data))


def events_table(chunks: list[dict]) -> pa.Table:
    """Event rows (chunks of parallel arrays) as a table sorted by mission time, then pass id.

    The string columns are built as dictionary indices and decoded by Arrow after the sort: the
    events of a 50 M-word archive run to millions of rows, and sorting or converting NumPy
    strings row by row was a tenth of the archive's build time (bench/bench_archive.py).
    """
    num = ("time_ns", "t_grr_s", "t_event_grr_s", "code")
    text = ("kind", "name", "station", "pass_id")
    data = {c: np.concatenate([np.asarray(ch[c]) for ch in chunks]) if chunks else np.empty(0) for c in num}
    enc = {c: _string_column([ch[c] for ch in chunks]) for c in text}
    pid_idx, pid_values = enc["pass_id"]
    pid_rank = np.argsort(np.argsort(np.array(pid_values, dtype=str), kind="stable")).astype(np.int32)
    t = data["t_grr_s"]
    order = np.lexsort((pid_rank[pid_idx] if pid_idx.size else pid_idx, t)) if t.size else np.empty(0, int)
    codes = data["code"].astype(np.int64)[order]

    def text_col(c: str) -> pa.Array:
        idx, values = enc[c]
        return pa.DictionaryArray.from_arrays(pa.array(idx[order], pa.int32()),
                                              pa.array(values, pa.string())).cast(pa.string())

    return pa.table({
        "time": pa.array(data["time_ns"].astype(np.int64)[order], _TS),
        "t_grr_s": pa.array(t.astype(np.float64)[order]),
        "t_event_grr_s": pa.array(data["t_event_grr_s"].astype(np.float64)[order]),
        "kind": text_col("kind"),
        "name": text_col("name"),
        "code": pa.array(codes),
        "code_octal": _octal9(codes),
        "station": text_col("station"),
        "pass_id": text_col("pass_id"),
    })


def issues_table(rows: list[Issue]) -> pa.Table:
    """The issues table: one row per :class:`lvdc.telemetry.recording.Issue`."""
    return pa.table({
        "file": pa.array([r.file for r in rows], pa.string()),
        "station": pa.array([r.station for r in rows], pa.string()),
        "pass_id": pa.array([r.pass_id for r in rows], pa.string()),
        "byte_offset": pa.array([r.offset for r in rows], pa.int64()),
        "frame": pa.array([r.frame for r in rows], pa.int64()),
        "kind": pa.array([r.kind for r in rows], pa.string()),
        "detail": pa.array([r.detail for r in rows], pa.string()),
        "length": pa.array([r.length for r in rows], pa.int64()),
        "raw": pa.array([r.raw for r in rows], pa.binary()),
    })


def write_table(table: pa.Table, path: Path) -> Path:
    """Write one Parquet file atomically (LZ4, our encodings where the columns exist)."""
    props = _writer_props()
    names = set(table.schema.names)
    props["use_dictionary"] = [c for c in props["use_dictionary"] if c in names]
    props["column_encoding"] = {k: v for k, v in props["column_encoding"].items() if k in names}
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path, errors=(pa.ArrowException,)) as tmp:
        pq.write_table(table, tmp, **props)
    return path

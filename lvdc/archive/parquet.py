"""The archive on disk: a hive-partitioned Parquet dataset and its manifest.

Layout (docs/archive.md)::

    ARCHIVE/
      manifest.json                                   counts that reconcile, outputs, dictionary identity
      _dictionary.json                                the dictionary the values were decoded with
      samples/mission=M/station=S/pass-NN.parquet     long table, one row per sample, sorted by time
      groups/<group>/mission=M/station=S/pass-NN.parquet  wide table per measurement group, one row per cycle
      events/mission=M/events.parquet                 discretes, interrupts, switch selector, commands, stations
      issues/mission=M/issues.parquet                 everything that could not be decoded or trusted

Files are written to a temporary name and renamed into place; the whole archive is built in a
temporary directory beside the target and renamed when complete, so an interrupted run leaves the
old archive or none. Times: ``time`` is ``timestamp[ns, tz=UTC]``; ``t_grr_s`` is float64 seconds
from guidance reference release. Units, descriptions and the dictionary's identity are in Arrow
field metadata and in the file's key-value metadata (``lvdc.columns``, ``lvdc.dictionary``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from lvdc.decoders.decode import QUALITY_FLAGS, SampleBatch
from lvdc.errors import ArchiveError
from lvdc.telemetry.dictionary import Dictionary

__all__ = ["SAMPLE_SCHEMA", "SamplesWriter", "WideWriter", "write_table", "atomic_write_text", "EVENT_PAIRS"]

_TS = pa.timestamp("ns", tz="UTC")
_STR = pa.dictionary(pa.int32(), pa.string())


def _field(name: str, typ, unit: str, description: str) -> pa.Field:
    return pa.field(name, typ, metadata={b"unit": unit.encode(), b"description": description.encode()})


SAMPLE_SCHEMA = pa.schema([
    _field("time", _TS, "ns UTC", "ground receipt time, corrected to the reference clock"),
    _field("t_grr_s", pa.float64(), "s", "mission time from guidance reference release"),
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

# (time word, identity word, event kind): MDD III.J item (6) and the self-describing words of issue 2
EVENT_PAIRS = (
    ("INTT", "INTW", "interrupt"),
    ("DINT", "DINW", "discrete_in"),
    ("DOUTT", "DOUTW", "discrete_out"),
    ("SST", "SSW", "switch_selector"),
    ("GCVT", "GCVW", "ground_command"),
    ("TBA", "TBAW", "station"),
)
# time bases are telemetered every cycle (TBN, the base; T(I), when it began): an event is a change


def atomic_write_text(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def _kv(dictionary: Dictionary, columns: dict, extra: dict | None = None) -> dict:
    meta = {
        "lvdc.dictionary": json.dumps({"name": dictionary.name, "sha256": dictionary.sha256}),
        "lvdc.columns": json.dumps(columns),
    }
    for k, v in (extra or {}).items():
        meta[f"lvdc.{k}"] = json.dumps(v)
    return meta


# statistics (min/max per row group) where queries prune on them; computing them for every column
# costs more than the encoding itself. zstd at its fast level -1: 4 % larger files than level 3, in
# about half the time (bench/bench_archive.py)
_STATS = ["time", "t_grr_s", "frame", "byte_offset", "cycle", "t_event_grr_s"]


def _writer_props() -> dict:
    return dict(
        compression="zstd",
        compression_level=-1,
        use_dictionary=["id_octal", "name", "source", "pass_id", "station", "kind", "file"],
        column_encoding={"value": "BYTE_STREAM_SPLIT", "t_grr_s": "BYTE_STREAM_SPLIT",
                         "time": "DELTA_BINARY_PACKED",
                         "frame": "DELTA_BINARY_PACKED", "byte_offset": "DELTA_BINARY_PACKED"},
        write_statistics=_STATS,
    )


class SamplesWriter:
    """Stream one pass's samples to ``samples/mission=M/station=S/pass-NN.parquet``.

    Batches arrive in file order, which is time order except where frames arrived out of order;
    each row group is sorted by time, and the file is rewritten sorted if batches overlap.
    """

    def __init__(self, root: Path, mission: str, info, dictionary: Dictionary, row_group_rows: int = 1 << 20,
                 stem: str | None = None):
        self.dir = root / "samples" / f"mission={mission}" / f"station={info.station}"
        self.dir.mkdir(parents=True, exist_ok=True)
        stem = stem or f"pass-{info.index:02d}"
        self.path = self.dir / f"{stem}.parquet"
        self.tmp = self.dir / f".{stem}.parquet.tmp"
        self.d = dictionary
        self.info = info
        columns = {f.name: {"unit": f.metadata[b"unit"].decode(), "description": f.metadata[b"description"].decode()}
                   for f in SAMPLE_SCHEMA}
        units = {m.name: m.unit for m in dictionary}  # the long table's value column has one unit per quantity
        schema = SAMPLE_SCHEMA.with_metadata(_kv(dictionary, columns, {"pass": info.pass_id, "station": info.station,
                                                                       "units": units}))
        props = _writer_props()
        props["use_dictionary"] = [c for c in props["use_dictionary"] if c in SAMPLE_SCHEMA.names]
        # every row group is sorted by time (and the file is rewritten sorted if batches overlap)
        props["sorting_columns"] = [pq.SortingColumn(0)]
        self._w = pq.ParquetWriter(self.tmp, schema, **props)
        self.schema = schema
        self.rows = 0
        self._last_t = None
        self.sorted = True
        # dictionary-encoded columns index a dense table: codes in the dictionary, then "unknown"
        self._dense = np.full(4096, len(dictionary), np.int32)
        for k, m in enumerate(dictionary):
            self._dense[m.id_code] = k
        self._names = pa.array([m.name for m in dictionary] + [""])
        self._octal = pa.array([m.id_octal for m in dictionary] + ["????"])
        self._source = {}
        self._pass = pa.array([info.pass_id])
        self.row_group_rows = row_group_rows
        self.counts = np.zeros(4096, np.int64)

    def write(self, s: SampleBatch, source: str = "realtime") -> None:
        n = len(s)
        if not n:
            return
        t = s.time_ns
        order = None if n < 2 or bool(np.all(t[1:] >= t[:-1])) else np.argsort(t, kind="stable")

        def o(a: np.ndarray) -> np.ndarray:
            return a if order is None else a[order]

        t = o(t)
        if self._last_t is not None and t[0] < self._last_t:
            self.sorted = False
        self._last_t = int(t[-1])
        ids = o(s.id_code)
        self.counts += np.bincount(ids, minlength=4096)
        dense = pa.array(self._dense[ids])
        zeros = pa.array(np.zeros(n, np.int32))
        cols = [
            pa.array(t, _TS),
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
        self._w.write_table(pa.Table.from_arrays(cols, schema=self.schema), row_group_size=self.row_group_rows)
        self.rows += n

    def close(self) -> Path | None:
        self._w.close()
        if not self.rows:
            self.tmp.unlink(missing_ok=True)
            return None
        if not self.sorted:  # rare: frames out of order across batches; a pass fits in memory then
            table = pq.read_table(self.tmp).sort_by("time")
            pq.write_table(table, self.tmp, **_writer_props(), sorting_columns=[pq.SortingColumn(0)])
        os.replace(self.tmp, self.path)
        return self.path


class WideWriter:
    """One wide table per measurement group and pass: one row per LVDC telemetry cycle.

    Rows are buffered per group and written in row groups of at least :attr:`ROW_GROUP_ROWS`.

    A cycle starts at each BTC word (begin of telemetry cycle, AS-206RAM); words before a pass's
    first BTC form cycle 0. A row holds the cycle's start (time and mission time of the group's
    first word in it) and, for each quantity of the group, the last value received in that cycle
    (NaN if none). Rows stream out as cycles close; the open cycle is carried to the next batch.
    """

    ROW_GROUP_ROWS = 1 << 17

    def __init__(self, root: Path, mission: str, info, dictionary: Dictionary):
        self.root, self.mission, self.info, self.d = root, mission, info, dictionary
        self.groups: dict[str, list] = {}
        for m in dictionary:
            self.groups.setdefault(m.group, []).append(m)
        self.group_names = list(self.groups)
        # int8 group numbers: a stable argsort of them is a radix sort, one pass
        self.group_of = np.full(4096, -1, np.int8)
        self.col_of = np.full(4096, -1, np.int64)
        for gi, g in enumerate(self.group_names):
            for ci, m in enumerate(self.groups[g]):
                self.group_of[m.id_code] = gi
                self.col_of[m.id_code] = ci
        self.btc = dictionary["BTC"].id_code if "BTC" in dictionary else -1
        self._carry = None  # (ids, value, time_ns, t_grr_s) of the open cycle
        self._carry_cycle = 0
        self._writers: dict[int, tuple] = {}  # group index -> (ParquetWriter, schema, tmp, path)
        self._pending: dict[int, list] = {}  # group index -> row batches not yet written

    def add(self, s: SampleBatch) -> None:
        if not len(s):
            return
        t = s.time_ns
        if t.size < 2 or bool(np.all(t[1:] >= t[:-1])):
            parts = [s.id_code, s.value, s.time_ns, s.t_grr_s]
        else:
            order = np.argsort(t, kind="stable")
            parts = [s.id_code[order], s.value[order], s.time_ns[order], s.t_grr_s[order]]
        if self._carry is not None:
            parts = [np.concatenate((c, p)) for c, p in zip(self._carry, parts)]
        ids, val, t, tg = parts
        is_btc = ids == self.btc
        cyc = self._carry_cycle - int(is_btc[0]) + np.cumsum(is_btc)
        last = int(cyc[-1])
        closed = cyc < last
        if closed.any():
            k = int(np.argmax(~closed))  # cycles are non-decreasing: the open one is the tail
            self._rows(cyc[:k], ids[:k], val[:k], t[:k], tg[:k])
            ids, val, t, tg = ids[k:], val[k:], t[k:], tg[k:]
        self._carry = (ids, val, t, tg)
        self._carry_cycle = last

    def _rows(self, cyc, ids, val, t, tg) -> None:
        g = self.group_of[ids]
        order = np.argsort(g, kind="stable")  # one pass splits the samples by group, keeping time order
        gs = g[order]
        bounds = np.searchsorted(gs, np.arange(len(self.group_names) + 1, dtype=np.int8))
        for gi in range(len(self.group_names)):
            a, b = bounds[gi], bounds[gi + 1]
            if a == b:
                continue
            sel = order[a:b]
            c, col = cyc[sel], self.col_of[ids[sel]]
            # c is non-decreasing (time order, stable split): rows start where it changes
            start = np.empty(c.size, bool)
            start[0] = True
            np.not_equal(c[1:], c[:-1], out=start[1:])
            first = np.flatnonzero(start)
            rows = c[first]
            grid = np.full((len(self.groups[self.group_names[gi]]), rows.size), np.nan)
            grid[col, np.cumsum(start) - 1] = val[sel]  # later samples overwrite: last value in the cycle
            w, schema, _, _ = self._writer(gi)
            head = sel[first]  # the first sample of each row
            arrays = [pa.array(rows), pa.array(t[head], _TS), pa.array(tg[head])]
            arrays += [pa.array(grid[k]) for k in range(grid.shape[0])]
            pend = self._pending.setdefault(gi, [])
            pend.append(pa.Table.from_arrays(arrays, schema=schema))
            if sum(x.num_rows for x in pend) >= self.ROW_GROUP_ROWS:  # row groups of >= 128 k rows
                self._flush(gi)

    def _flush(self, gi: int) -> None:
        pend = self._pending.pop(gi, [])
        if pend:
            self._writers[gi][0].write_table(pa.concat_tables(pend))

    def _writer(self, gi: int):
        if gi not in self._writers:
            ms = self.groups[self.group_names[gi]]
            fields = [_field("cycle", pa.int64(), "", "telemetry cycle within the pass (from BTC words)"),
                      _field("time", _TS, "ns UTC", "ground time of the cycle's first word of this group"),
                      _field("t_grr_s", pa.float64(), "s", "mission time of the cycle's first word of this group")]
            fields += [_field(m.name, pa.float64(), m.unit, m.description) for m in ms]
            columns = {f.name: {"unit": f.metadata[b"unit"].decode(), "description": f.metadata[b"description"].decode()}
                       for f in fields}
            schema = pa.schema(fields).with_metadata(_kv(self.d, columns, {"group": self.group_names[gi],
                                                                           "pass": self.info.pass_id}))
            path = (self.root / "groups" / self.group_names[gi] / f"mission={self.mission}"
                    / f"station={self.info.station}" / f"pass-{self.info.index:02d}.parquet")
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f".{path.name}.tmp")
            w = pq.ParquetWriter(tmp, schema, compression="zstd", compression_level=-1,
                                 column_encoding={"time": "DELTA_BINARY_PACKED", "cycle": "DELTA_BINARY_PACKED"},
                                 use_dictionary=False, write_statistics=["cycle", "time", "t_grr_s"])
            self._writers[gi] = (w, schema, tmp, path)
        return self._writers[gi]

    def close(self) -> list[Path]:
        if self._carry is not None and self._carry[0].size:
            ids, val, t, tg = self._carry
            self._rows(np.full(ids.size, self._carry_cycle), ids, val, t, tg)
        self._carry = None
        out = []
        for gi in sorted(self._writers):
            self._flush(gi)
            w, _, tmp, path = self._writers[gi]
            w.close()
            os.replace(tmp, path)
            out.append(path)
        return out


def write_table(table: pa.Table, path: Path) -> Path:
    """Write one Parquet file atomically (zstd, our encodings where the columns exist)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    props = _writer_props()
    names = set(table.schema.names)
    props["use_dictionary"] = [c for c in props["use_dictionary"] if c in names]
    props["column_encoding"] = {k: v for k, v in props["column_encoding"].items() if k in names}
    try:
        pq.write_table(table, tmp, **props)
    except (pa.ArrowException, OSError) as exc:
        tmp.unlink(missing_ok=True)
        raise ArchiveError(f"cannot write {path}: {exc}") from exc
    os.replace(tmp, path)
    return path

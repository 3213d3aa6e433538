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
    _field("station_time", _TS, "ns UTC", "the station's own time tag of the word"),
    _field("id_octal", _STR, "", "identification code, mode << 9 | channel, 4 octal digits"),
    _field("name", _STR, "", "dictionary mnemonic"),
    _field("value", pa.float64(), "see unit", "engineering value in the quantity's unit"),
    _field("unit", _STR, "", "unit of value"),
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


def _writer_props() -> dict:
    return dict(
        compression="zstd",
        use_dictionary=["id_octal", "name", "unit", "source", "pass_id", "station", "kind", "file"],
        column_encoding={"value": "BYTE_STREAM_SPLIT", "t_grr_s": "BYTE_STREAM_SPLIT",
                         "time": "DELTA_BINARY_PACKED", "station_time": "DELTA_BINARY_PACKED",
                         "frame": "DELTA_BINARY_PACKED", "byte_offset": "DELTA_BINARY_PACKED"},
        write_statistics=True,
    )


class SamplesWriter:
    """Stream one pass's samples to ``samples/mission=M/station=S/pass-NN.parquet``.

    Batches arrive in file order, which is time order except where frames arrived out of order;
    each row group is sorted by time, and the file is rewritten sorted if batches overlap.
    """

    def __init__(self, root: Path, mission: str, info, dictionary: Dictionary, row_group_rows: int = 1 << 20):
        self.dir = root / "samples" / f"mission={mission}" / f"station={info.station}"
        self.dir.mkdir(parents=True, exist_ok=True)
        self.path = self.dir / f"pass-{info.index:02d}.parquet"
        self.tmp = self.dir / f".pass-{info.index:02d}.parquet.tmp"
        self.d = dictionary
        self.info = info
        columns = {f.name: {"unit": f.metadata[b"unit"].decode(), "description": f.metadata[b"description"].decode()}
                   for f in SAMPLE_SCHEMA}
        schema = SAMPLE_SCHEMA.with_metadata(_kv(dictionary, columns, {"pass": info.pass_id, "station": info.station}))
        props = _writer_props()
        props["use_dictionary"] = [c for c in props["use_dictionary"] if c in SAMPLE_SCHEMA.names]
        self._w = pq.ParquetWriter(self.tmp, schema, **props)
        self.schema = schema
        self.rows = 0
        self._last_t = None
        self.sorted = True
        self._names = np.array([m.name if m else "" for m in (dictionary.get(c) for c in range(4096))], dtype=object)
        self._units = np.array([m.unit if m else "" for m in (dictionary.get(c) for c in range(4096))], dtype=object)
        self._octal = np.array([f"{c:04o}" for c in range(4096)], dtype=object)
        self.row_group_rows = row_group_rows
        self.counts = np.zeros(4096, np.int64)

    def write(self, s: SampleBatch, source: str = "realtime") -> None:
        n = len(s)
        if not n:
            return
        order = np.argsort(s.time_ns, kind="stable")
        t = s.time_ns[order]
        if self._last_t is not None and t[0] < self._last_t:
            self.sorted = False
        self._last_t = int(t[-1])
        ids = s.id_code[order].astype(np.int64)
        self.counts += np.bincount(ids, minlength=4096)
        uniq, inv = np.unique(ids, return_inverse=True)

        def dict_col(table: np.ndarray) -> pa.DictionaryArray:
            return pa.DictionaryArray.from_arrays(pa.array(inv.astype(np.int32)), pa.array(list(table[uniq]), pa.string()))

        cols = [
            pa.array(t, _TS),
            pa.array(s.t_grr_s[order]),
            pa.array(s.station_time_ns[order], _TS),
            dict_col(self._octal),
            dict_col(self._names),
            pa.array(s.value[order]),
            dict_col(self._units),
            pa.array(s.data_bits[order]),
            pa.DictionaryArray.from_arrays(pa.array(np.zeros(n, np.int32)), pa.array([source])),
            pa.DictionaryArray.from_arrays(pa.array(np.zeros(n, np.int32)), pa.array([self.info.pass_id])),
            pa.array(s.quality[order]),
            pa.array(s.frame[order]),
            pa.array(s.byte_offset[order]),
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
            pq.write_table(table, self.tmp, **_writer_props())
        os.replace(self.tmp, self.path)
        return self.path


class WideWriter:
    """One wide table per measurement group and pass: one row per LVDC telemetry cycle.

    A cycle starts at each BTC word (begin of telemetry cycle, AS-206RAM); words before a pass's
    first BTC form cycle 0. A row holds the cycle's start (time and mission time of its first word)
    and, for each quantity of the group, the last value received in that cycle (NaN if none).
    """

    def __init__(self, root: Path, mission: str, info, dictionary: Dictionary):
        self.root, self.mission, self.info, self.d = root, mission, info, dictionary
        self.groups: dict[str, list] = {}
        for m in dictionary:
            self.groups.setdefault(m.group, []).append(m)
        self.group_of = np.full(4096, -1, np.int64)
        self.col_of = np.full(4096, -1, np.int64)
        self.group_names = list(self.groups)
        for gi, g in enumerate(self.group_names):
            for ci, m in enumerate(self.groups[g]):
                self.group_of[m.id_code] = gi
                self.col_of[m.id_code] = ci
        self.btc = dictionary["BTC"].id_code if "BTC" in dictionary else -1
        self.cycle = 0
        self.parts: dict[int, list] = {gi: [] for gi in range(len(self.group_names))}

    def add(self, s: SampleBatch) -> None:
        """Accumulate per-cycle rows (a pass's wide rows are small: one per cycle per group)."""
        n = len(s)
        if not n:
            return
        order = np.argsort(s.time_ns, kind="stable")
        ids = s.id_code[order].astype(np.int64)
        cyc = self.cycle + np.cumsum(ids == self.btc)
        self.cycle = int(cyc[-1])
        g = self.group_of[ids]
        for gi in np.unique(g[g >= 0]).tolist():
            sel = g == gi
            self.parts[gi].append((cyc[sel], self.col_of[ids[sel]], s.value[order][sel],
                                   s.time_ns[order][sel], s.t_grr_s[order][sel]))

    def close(self) -> list[Path]:
        out = []
        for gi, chunks in self.parts.items():
            if not chunks:
                continue
            cyc, col, val, t, tg = (np.concatenate(c) for c in zip(*chunks))
            ms = self.groups[self.group_names[gi]]
            rows, first = np.unique(cyc, return_index=True)
            row = np.searchsorted(rows, cyc)
            grid = np.full((rows.size, len(ms)), np.nan)
            grid[row, col] = val  # later samples overwrite earlier ones: the last value in the cycle
            fields = [_field("cycle", pa.int64(), "", "telemetry cycle within the pass (from BTC words)"),
                      _field("time", _TS, "ns UTC", "ground time of the cycle's first word of this group"),
                      _field("t_grr_s", pa.float64(), "s", "mission time of the cycle's first word of this group")]
            fields += [_field(m.name, pa.float64(), m.unit, m.description) for m in ms]
            columns = {f.name: {"unit": f.metadata[b"unit"].decode(), "description": f.metadata[b"description"].decode()}
                       for f in fields}
            schema = pa.schema(fields).with_metadata(_kv(self.d, columns, {"group": self.group_names[gi],
                                                                           "pass": self.info.pass_id}))
            arrays = [pa.array(rows), pa.array(t[first], _TS), pa.array(tg[first])]
            arrays += [pa.array(grid[:, k]) for k in range(len(ms))]
            path = (self.root / "groups" / self.group_names[gi] / f"mission={self.mission}"
                    / f"station={self.info.station}" / f"pass-{self.info.index:02d}.parquet")
            write_table(pa.Table.from_arrays(arrays, schema=schema), path)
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

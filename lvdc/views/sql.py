"""SQL over an archive (issue 16, item 3): the library behind ``lvdc sql ARCHIVE [QUERY]``.

:func:`connect` opens an in-memory DuckDB database (embedded: nothing to start, no file written)
whose views read the archive's Parquet files where they lie (``read_parquet``) and whose small
tables come from its ``manifest.json`` and ``_dictionary.json``. The archive is only read: no
database file is made, and a statement that could write (``COPY``, ``CREATE``, ``ATTACH``,
``INSTALL``, …) is refused before it runs (:data:`READ_STATEMENTS`). Results are
:class:`pyarrow.Table`; :func:`write_parquet` writes one atomically.

Views (docs/archive.md, "SQL"): ``samples``, ``duplicates``, ``quarantine``, one per measurement
group (``navigation``, ``gimbal``, …; ``group_<name>`` where a group's name is taken), ``events``,
``issues``, ``passes``, ``coverage``, ``gaps``, ``manifest``, ``dictionary`` and ``units``.

Times: every UTC time is a ``TIMESTAMP_NS`` column (UTC, to the nanosecond, no zone attached: DuckDB's
zone-aware type needs its ICU extension, which is not always there); ``t_grr_s`` beside it is the
mission time. Units: ``samples`` (and ``duplicates``) give ``value`` in the LVDC's own unit
(``unit``) and ``value_conv`` in the conventional one (``unit_conv``: degrees for angles, m, m/s,
m/s², s); each group view adds ``Q_<unit>`` beside every quantity ``Q`` whose conventional unit
differs (``THETX_deg``, ``ACCX_m_s``). The factors are :mod:`lvdc.telemetry.units`, as written in
the archive's ``_dictionary.json``.

>>> statement_complete("select 1"), statement_complete("select ';'"), statement_complete("select 1;")
(False, False, True)
"""

from __future__ import annotations

import bisect
import csv
import decimal
import io
import json
import math
import re
import tempfile
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from lvdc._files import atomic_path
from lvdc.errors import ArchiveError, QueryError
from lvdc.telemetry.units import UNITS

__all__ = ["ArchiveSql", "connect", "query", "FIXED_VIEWS", "READ_STATEMENTS", "write_parquet", "json_rows",
           "text_rows", "csv_text", "statement_complete"]

#: The views every archive has, and what each holds (``.tables`` in the prompt lists them).
FIXED_VIEWS = {
    "samples": "one row per sample (real-time and reconstructed): time (UTC), t_grr_s, value in the LVDC's "
               "unit and value_conv in the conventional unit_conv",
    "duplicates": "the copies of words another, overlapping pass also received (samples' columns)",
    "quarantine": "words that are not samples: their bytes, offset and reason",
    "events": "time bases, interrupts, discretes, switch selector, commands: event_time (UTC), time_base "
              "and t_in_base_s",
    "issues": "every issue row: file, station, pass, byte offset, frame, kind, detail",
    "passes": "one row per station pass, from the manifest: times (UTC), frames, words, samples, issues",
    "coverage": "intervals of mission time some station covered (UTC and t_grr_s), with their passes",
    "gaps": "intervals no station covered (UTC and t_grr_s), with their duration",
    "manifest": "the manifest's scalar fields and totals, one row",
    "dictionary": "the dictionary the values were decoded with, each unit with its conventional one",
    "units": "every unit: the conventional unit, the factor to it and what it means",
}

#: Statement kinds ``lvdc sql`` runs: reads only (DuckDB's ``StatementType`` names).
READ_STATEMENTS = ("SELECT", "EXPLAIN", "PRAGMA", "CALL")

_TABLES = ("samples", "duplicates", "quarantine", "events", "issues")
_TIMES_FROM_MANIFEST = ("coverage", "gaps")


def _duckdb():
    try:
        import duckdb
    except ImportError as exc:  # an optional extra
        raise QueryError("lvdc sql needs DuckDB: pip install 'lvdc[sql]'") from exc
    return duckdb


def _ident(name: str) -> str:
    """``name`` as a quoted SQL identifier."""
    return '"' + name.replace('"', '""') + '"'


def _literal(text: str) -> str:
    return "'" + text.replace("'", "''") + "'"


def _read_json(path: Path, root: Path, kind: type):
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ArchiveError(f"not an lvdc archive: {root} has no {path.name}") from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
        raise ArchiveError(f"damaged archive: cannot read {path}: {reason}") from exc
    if not isinstance(doc, kind):
        raise ArchiveError(f"damaged archive: {path} holds a JSON {type(doc).__name__}, expected a {kind.__name__}")
    return doc


def _parquet_files(base: Path) -> list[Path]:
    """The Parquet files under ``base`` (none if it does not exist); hidden names (a writer's
    temporary file) are not the archive's."""
    if not base.exists():
        return []
    if not base.is_dir():
        raise ArchiveError(f"damaged archive: {base} is not a folder")
    return sorted(p for p in base.rglob("*.parquet")
                  if p.is_file() and not any(part.startswith(".") for part in p.relative_to(base).parts))


def _utc_ns(text, where: str, path: Path) -> int | None:
    """An ISO UTC time from the manifest (``1966-07-05T14:53:37.229411487Z``) as ns since 1970."""
    if text is None:
        return None
    try:
        return int(np.datetime64(str(text).removesuffix("Z"), "ns").astype(np.int64))
    except ValueError:
        raise ArchiveError(f"damaged archive: {path} {where}: expected an ISO UTC time, found {text!r}") from None


#: A small table built here, column by column: name -> (DuckDB type, values). Not Arrow: building
#: an Arrow array from Python values, or handing Arrow to DuckDB, imports pandas (seconds on a busy
#: machine, for tables of a hundred rows).
Columns = dict


def _iso(values_ns: list) -> list:
    """ns since 1970 (or None) as ISO 8601 text DuckDB casts to ``TIMESTAMP_NS`` exactly."""
    arr = np.array([0 if v is None else v for v in values_ns], dtype=np.int64).astype("datetime64[ns]")
    return [None if v is None else t for v, t in zip(values_ns, np.datetime_as_string(arr, unit="ns").tolist())]


def _sql_value(v, typ: str) -> str:
    """One value of a :data:`Columns` table as an SQL literal (text quoted, so nothing is code)."""
    if v is None:
        return "NULL"
    if typ == "TIMESTAMP_NS":
        return f"CAST({_literal(str(v))} AS TIMESTAMP_NS)"
    if isinstance(v, bool):
        return "TRUE" if v else "FALSE"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else f"CAST('{v}' AS DOUBLE)"
    if isinstance(v, list):
        return "[" + ", ".join(_sql_value(x, typ.removesuffix("[]")) for x in v) + "]"
    return _literal(str(v))


def _infer(values: list) -> tuple[str, list]:
    """A manifest or dictionary column: its DuckDB type; anything nested as JSON text."""
    present = [v for v in values if v is not None]
    if any(isinstance(v, (dict, list)) for v in present):
        return "VARCHAR", [None if v is None else json.dumps(v) for v in values]
    if present and all(isinstance(v, bool) for v in present):
        return "BOOLEAN", values
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return "BIGINT", values
    if present and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        return "DOUBLE", [None if v is None else float(v) for v in values]
    return "VARCHAR", [None if v is None else str(v) for v in values]


def _duck_type(t: pa.DataType) -> str:
    """The DuckDB column type for an Arrow type of the archive writer's schemas."""
    if pa.types.is_dictionary(t):
        t = t.value_type
    if pa.types.is_timestamp(t):
        return "TIMESTAMP_NS"
    for test, name in ((pa.types.is_boolean, "BOOLEAN"), (pa.types.is_uint8, "UTINYINT"),
                       (pa.types.is_uint32, "UINTEGER"), (pa.types.is_integer, "BIGINT"),
                       (pa.types.is_floating, "DOUBLE"), (pa.types.is_binary, "BLOB"),
                       (pa.types.is_fixed_size_binary, "BLOB")):
        if test(t):
            return name
    return "VARCHAR"


def _is_time(duck_type: str) -> bool:
    t = str(duck_type).upper()
    return t.startswith("TIMESTAMP")


class ArchiveSql:
    """An archive opened for SQL: an in-memory DuckDB connection with a view for every table.

    Use :func:`connect`. ``views`` maps each view's name to what it holds. Close it (or use it as a
    context manager) when done; nothing is written anywhere.
    """

    def __init__(self, archive: str | Path):
        duckdb = _duckdb()
        self.archive = Path(archive)
        root = self.archive
        if not root.exists():
            raise ArchiveError(f"cannot read archive {root}: no such folder")
        if not root.is_dir():
            raise ArchiveError(f"not an lvdc archive: {root} is a file, expected an archive folder (lvdc decode --out)")
        self.manifest = _read_json(root / "manifest.json", root, dict)
        self._dictionary_rows = _read_json(root / "_dictionary.json", root, list)
        g = self.manifest.get("grr_utc_ns")
        self.grr_ns = g if isinstance(g, int) and not isinstance(g, bool) else None
        files = {t: _parquet_files(root / t) for t in _TABLES}
        groups: dict[str, list[Path]] = {}
        gdir = root / "groups"
        if gdir.is_dir():
            for d in sorted(p for p in gdir.iterdir() if p.is_dir() and not p.name.startswith(".")):
                groups[d.name] = _parquet_files(d)
        # no database file, and no extension fetched from the network; a query that spills goes to
        # the system's temporary folder, never the current one (which may be the archive)
        self._con = duckdb.connect(":memory:", config={
            "autoinstall_known_extensions": False,
            "temp_directory": str(Path(tempfile.gettempdir()) / "lvdc-sql"),
        })
        self.views: dict[str, str] = {}
        try:
            self._build(files, groups)
        except duckdb.Error as exc:  # a file DuckDB cannot read: its message names it
            self._con.close()
            raise ArchiveError(f"damaged archive {root}: {str(exc).split(chr(10))[0]}") from exc

    # ---- building the views ----------------------------------------------------------------

    def _register(self, name: str, cols: Columns, what: str | None = None) -> None:
        """A small table built here (from the manifest, the dictionary, the events) as a table of
        the in-memory database (:data:`Columns`), its values written as SQL literals."""
        decl = ", ".join(f"{_ident(c)} {typ}" for c, (typ, _) in cols.items())
        self._con.execute(f"CREATE TABLE {_ident(name)} ({decl})")
        # values as SQL literals, one INSERT for the table: bound parameters cost ~0.1 ms each here
        literal = [[_sql_value(v, typ) for v in values] for typ, values in cols.values()]
        rows = [f"({', '.join(r)})" for r in zip(*literal)]
        if rows:
            self._con.execute(f"INSERT INTO {_ident(name)} VALUES {', '.join(rows)}")
        if what:
            self.views[name] = what

    def _raw(self, name: str, paths: list[Path], empty: pa.Schema, partitions: tuple[str, ...]) -> list[tuple]:
        """A view ``_raw_NAME`` over the files (hive partitions as text columns); an empty table
        of the writer's schema when there are none. Returns its columns ``(name, type)``."""
        raw = _ident("_raw_" + name)
        if paths:
            listing = ", ".join(_literal(str(p)) for p in paths)
            self._con.execute(f"CREATE VIEW {raw} AS SELECT * FROM read_parquet([{listing}], "
                              "hive_partitioning = true, hive_types_autocast = false, union_by_name = true)")
        else:
            cols = {f.name: (_duck_type(f.type), []) for f in empty}
            cols.update({part: ("VARCHAR", []) for part in partitions if part not in cols})
            self._register("_raw_" + name, cols)
        return [(r[0], r[1]) for r in self._con.execute(f"DESCRIBE {raw}").fetchall()]

    @staticmethod
    def _select(columns: list[tuple], alias: str, after: dict[str, list[str]] | None = None) -> str:
        """The select list: zone-aware times cast to ``TIMESTAMP_NS`` (UTC), extra expressions
        after the column they belong to."""
        out = []
        for name, typ in columns:
            col = f"{alias}.{_ident(name)}"
            typ = str(typ).upper()
            if "TIME ZONE" in typ or typ.startswith("TIMESTAMPTZ"):  # zone-aware: to UTC without a zone
                out.append(f"CAST({col} AS TIMESTAMP_NS) AS {_ident(name)}")
            else:
                out.append(col)
            out.extend((after or {}).get(name, []))
        return ", ".join(out)

    def _build(self, files: dict[str, list[Path]], groups: dict[str, list[Path]]) -> None:
        entries = self._dictionary_entries()
        self._register("dictionary", {k: _infer([r.get(k) for r in entries]) for k in dict.fromkeys(
            k for r in entries for k in r)} or {c: ("DOUBLE" if c == "factor_conv" else "VARCHAR", [])
                                          for c in ("name", "unit", "unit_conv", "factor_conv")},
            FIXED_VIEWS["dictionary"])
        u = list(UNITS.values())
        self._register("units", {"unit": ("VARCHAR", [x.lvdc for x in u]),
                                 "unit_conv": ("VARCHAR", [x.conventional for x in u]),
                                 "factor_conv": ("DOUBLE", [x.factor for x in u]),
                                 "explanation": ("VARCHAR", [x.explanation for x in u])}, FIXED_VIEWS["units"])
        schemas = _writer_schemas([t for t in _TABLES if not files[t]])
        for name in ("samples", "duplicates"):
            cols = self._raw(name, files[name], schemas.get(name), ("mission", "station"))
            units = ["d.unit", "s.value * d.factor_conv AS value_conv", "d.unit_conv"]
            self._con.execute(
                f"CREATE VIEW {name} AS SELECT {self._select(cols, 's', {'value': units})} FROM _raw_{name} s "
                "LEFT JOIN dictionary d ON s.name = d.name")
            self.views[name] = FIXED_VIEWS[name]
        for name, parts in (("quarantine", ("mission", "station")), ("issues", ("mission",))):
            cols = self._raw(name, files[name], schemas.get(name), parts)
            self._con.execute(f"CREATE VIEW {name} AS SELECT {self._select(cols, 'q')} FROM _raw_{name} q")
            self.views[name] = FIXED_VIEWS[name]
        self._raw("events", files["events"], schemas.get("events"), ("mission",))
        self._register("events", self._events_table(), FIXED_VIEWS["events"])
        self._register("passes", self._passes_table(), FIXED_VIEWS["passes"])
        for name in _TIMES_FROM_MANIFEST:
            self._register(name, self._intervals_table(name), FIXED_VIEWS[name])
        self._register("manifest", self._manifest_table(), FIXED_VIEWS["manifest"])
        conv = {r["name"]: r for r in entries}
        for group, paths in groups.items():
            view = group if group not in FIXED_VIEWS else f"group_{group}"
            cols = self._raw("group_" + group, paths, pa.schema([]), ("mission", "station"))
            names = {c for c, _ in cols}
            after = {}
            for c, _ in cols:
                d = conv.get(c)
                if d and d.get("factor_conv") is not None and d.get("unit_conv") not in (None, d.get("unit")):
                    extra = f"{c}_{re.sub(r'[^A-Za-z0-9]+', '_', d['unit_conv']).strip('_')}"
                    if extra not in names:
                        after[c] = [f"g.{_ident(c)} * {float(d['factor_conv'])!r} AS {_ident(extra)}"]
            self._con.execute(f"CREATE VIEW {_ident(view)} AS SELECT {self._select(cols, 'g', after)} "
                              f"FROM {_ident('_raw_group_' + group)} g")
            self.views[view] = (f"wide table of the {group} group: each quantity, its time (UTC) and t_grr_s; "
                                 "pass_id names each row's pass")

    def _dictionary_entries(self) -> list[dict]:
        """``_dictionary.json`` with each unit's conventional unit, factor and explanation (from
        the file; an archive written before they were added gets them from units.py)."""
        path = self.archive / "_dictionary.json"
        rows = []
        for i, r in enumerate(self._dictionary_rows):
            if not isinstance(r, dict) or not isinstance(r.get("name"), str) or not isinstance(r.get("unit"), str):
                raise ArchiveError(f"damaged archive: {path} entry {i}: expected an object with a name and a unit")
            u = UNITS.get(r["unit"])
            f = r.get("factor_conv", u and u.factor)
            rows.append({**r, "unit_conv": r.get("unit_conv", u and u.conventional),
                         "factor_conv": float(f) if isinstance(f, (int, float)) and not isinstance(f, bool) else None,
                         "unit_explanation": r.get("unit_explanation", u and u.explanation)})
        return rows

    def _events_table(self) -> Columns:
        """The events with ``event_time`` (UTC, from the event's own time word), the time base in
        force and the time in it (the latest time-base event at or before the event; null before the
        first one received)."""
        described = [(r[0], r[1]) for r in self._con.execute("DESCRIBE _raw_events").fetchall()]
        names = [r[0] for r in described]
        sel = ", ".join(f"epoch_ns({_ident(n)})" if _is_time(t) else _ident(n) for n, t in described)
        rows = self._con.execute(f"SELECT {sel} FROM _raw_events ORDER BY t_event_grr_s, t_grr_s").fetchall()
        values = dict(zip(names, map(list, zip(*rows)))) if rows else {n: [] for n in names}
        te = values["t_event_grr_s"]
        finite = [v is not None and math.isfinite(v) for v in te]
        starts = sorted((v, code) for v, code, kind, ok in zip(te, values["code"], values["kind"], finite)
                        if ok and kind == "time_base")
        base, t_in = [], []
        for v, ok in zip(te, finite):
            k = bisect.bisect_right([s for s, _ in starts], v) - 1 if ok else -1
            base.append(starts[k][1] if k >= 0 else None)
            t_in.append(v - starts[k][0] if k >= 0 else None)
        cols: Columns = {}
        for n, t in described:
            cols[n] = ("TIMESTAMP_NS", _iso(values[n])) if _is_time(t) else (str(t), values[n])
            if n == "t_event_grr_s":
                cols["event_time"] = ("TIMESTAMP_NS", self._at(te))
        cols["time_base"] = ("BIGINT", base)
        cols["t_in_base_s"] = ("DOUBLE", t_in)
        return cols

    def _passes_table(self) -> Columns:
        path = self.archive / "manifest.json"
        passes = self.manifest.get("passes") or []
        if not isinstance(passes, list) or not all(isinstance(p, dict) for p in passes):
            raise ArchiveError(f"damaged archive: {path} passes: expected a list of objects")
        cols: Columns = {"mission": ("VARCHAR", [str(self.manifest.get("mission"))] * len(passes))}
        for k in dict.fromkeys(k for p in passes for k in p):
            values = [p.get(k) for p in passes]
            if k.endswith("_utc"):
                cols[k] = ("TIMESTAMP_NS", _iso([_utc_ns(v, f"passes[{i}].{k}", path) for i, v in enumerate(values)]))
            else:
                cols[k] = _infer(values)
        cols.setdefault("pass_id", ("VARCHAR", []))
        return cols

    def _at(self, t_grr_s: list) -> list:
        """Mission times as UTC (ISO text for :meth:`_register`); null when the GRR is unknown."""
        if self.grr_ns is None:
            return [None] * len(t_grr_s)
        return _iso([None if v is None or not math.isfinite(v) else self.grr_ns + round(v * 1e9) for v in t_grr_s])

    def _intervals_table(self, name: str) -> Columns:
        path = self.archive / "manifest.json"
        rows = self.manifest.get(name) or []
        ok = isinstance(rows, list) and all(
            isinstance(r, dict) and all(isinstance(r.get(k), (int, float)) and not isinstance(r.get(k), bool)
                                        for k in ("from_t_grr_s", "to_t_grr_s")) for r in rows)
        if not ok:
            raise ArchiveError(f"damaged archive: {path} {name}: expected a list of intervals with from_t_grr_s "
                               "and to_t_grr_s")
        lo = [float(r["from_t_grr_s"]) for r in rows]
        hi = [float(r["to_t_grr_s"]) for r in rows]
        cols: Columns = {"from_time": ("TIMESTAMP_NS", self._at(lo)), "to_time": ("TIMESTAMP_NS", self._at(hi)),
                         "from_t_grr_s": ("DOUBLE", lo), "to_t_grr_s": ("DOUBLE", hi),
                         "duration_s": ("DOUBLE", [b - a for a, b in zip(lo, hi)])}
        if name == "coverage":
            cols["passes"] = ("VARCHAR[]", [[str(x) for x in r.get("passes") or []] for r in rows])
        return cols

    def _manifest_table(self) -> Columns:
        m = self.manifest
        cols: Columns = {k: _infer([v]) for k, v in m.items() if v is None or isinstance(v, (str, int, float, bool))}
        totals = m.get("totals") if isinstance(m.get("totals"), dict) else {}
        cols.update({f"total_{k}": _infer([v]) for k, v in totals.items() if isinstance(v, (int, float))})
        if "grr_utc" in cols:
            cols["grr_utc"] = ("TIMESTAMP_NS", _iso([_utc_ns(m["grr_utc"], "grr_utc", self.archive / "manifest.json")]))
        return cols or {"mission": ("VARCHAR", [None])}

    # ---- queries ---------------------------------------------------------------------------

    def query(self, sql: str) -> pa.Table:
        """Run ``sql`` (one or more read statements; the last one's result is returned).

        Raises
        ------
        QueryError
            DuckDB's message for a query that fails, or a statement that is not a read.
        """
        duckdb = _duckdb()
        try:
            statements = duckdb.extract_statements(sql)
        except duckdb.Error as exc:
            raise QueryError(str(exc)) from exc
        if not statements:
            raise QueryError("no SQL statement given")
        for st in statements:
            kind = getattr(st.type, "name", str(st.type)).rsplit(".", 1)[-1]
            if kind not in READ_STATEMENTS:
                raise QueryError(f"lvdc sql only reads the archive: a {kind} statement is not run "
                                 f"(expected {', '.join(READ_STATEMENTS)}; --parquet/--csv/--json write results)")
        try:
            rel = self._con.sql(sql)
            return pa.schema([]).empty_table() if rel is None else _fetch(rel)
        except duckdb.Error as exc:
            raise QueryError(str(exc)) from exc

    def close(self) -> None:
        self._con.close()

    def __enter__(self) -> ArchiveSql:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _fetch(rel) -> pa.Table:
    """A relation's rows as Arrow (DuckDB 2 calls it ``to_arrow_table``, DuckDB 1 ``arrow``)."""
    fetch = getattr(rel, "to_arrow_table", None) or rel.arrow
    return fetch()


def _writer_schemas(empty: list[str]) -> dict[str, pa.Schema]:
    """The archive writer's schemas of the tables with no files, for their (empty) views: the
    writer is imported only then (it imports numba), and only what is needed is built."""
    if not empty:
        return {}
    from lvdc.archive import parquet as w

    make = {"samples": lambda: w.SAMPLE_SCHEMA, "duplicates": lambda: w.SAMPLE_SCHEMA,
            "quarantine": lambda: w.QUARANTINE_SCHEMA, "events": lambda: w.events_table([]).schema,
            "issues": lambda: w.issues_table([]).schema}
    return {t: make[t]() for t in empty}


def connect(archive: str | Path) -> ArchiveSql:
    """Open ``archive`` (a folder ``lvdc decode`` wrote) for SQL.

    Raises
    ------
    ArchiveError
        The folder is missing, is not an archive, or a file of it cannot be read (named).
    """
    return ArchiveSql(archive)


def query(archive: str | Path, sql: str) -> pa.Table:
    """One query over ``archive``: ``query("ARCHIVE", "select count(*) from samples")``."""
    with connect(archive) as db:
        return db.query(sql)


# ---- results as text, JSON, CSV and Parquet ---------------------------------------------------


def _strings(col: pa.ChunkedArray) -> list:
    """A column as display strings (None for null): UTC times as ISO 8601 with ``Z``."""
    t = col.type
    if pa.types.is_timestamp(t):
        # nulls filled before NumPy: an int64 column with nulls would become float64 and lose the ns
        ns = pc.fill_null(pc.cast(col.cast(pa.timestamp(t.unit)), pa.int64()), 0).to_numpy(zero_copy_only=False)
        valid = ~np.asarray(col.is_null().to_numpy(zero_copy_only=False), dtype=bool)
        text = np.datetime_as_string(np.where(valid, ns, 0).astype(f"datetime64[{t.unit}]"), unit=t.unit)
        return [f"{s}Z" if ok else None for s, ok in zip(text.tolist(), valid.tolist())]
    values = col.to_pylist()
    if pa.types.is_floating(t):
        return [None if v is None else repr(v) for v in values]
    if pa.types.is_binary(t) or pa.types.is_fixed_size_binary(t) or pa.types.is_large_binary(t):
        return [None if v is None else v.hex() for v in values]
    if pa.types.is_boolean(t):
        return [None if v is None else ("true" if v else "false") for v in values]
    if pa.types.is_nested(t):
        return [None if v is None else json.dumps(v, default=str) for v in values]
    return [None if v is None else str(v) for v in values]


def text_rows(table: pa.Table) -> list[list]:
    """Rows of display strings (None for null), column by column as :func:`_strings` writes them."""
    cols = [_strings(c) for c in table.columns]
    return [list(r) for r in zip(*cols)] if cols else []


def _json_value(v):
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, decimal.Decimal):
        return int(v) if v == v.to_integral_value() else float(v)
    if isinstance(v, bytes):
        return v.hex()
    if isinstance(v, list):
        return [_json_value(x) for x in v]
    if isinstance(v, dict):
        return {k: _json_value(x) for k, x in v.items()}
    return v


def json_rows(table: pa.Table) -> list[dict]:
    """Rows as JSON-ready dicts: UTC times as ISO 8601 strings with ``Z``, non-finite floats as
    null, bytes as hex, integer decimals (DuckDB's ``sum``) as integers."""
    cols = []
    for c in table.columns:
        if pa.types.is_timestamp(c.type):
            cols.append(_strings(c))
        else:
            cols.append([_json_value(v) for v in c.to_pylist()])
    return [dict(zip(table.column_names, r)) for r in zip(*cols)] if cols else []


def csv_text(table: pa.Table) -> str:
    """The table as CSV: a header, then the rows as :func:`text_rows` (null is empty)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(table.column_names)
    for row in text_rows(table):
        w.writerow(["" if v is None else v for v in row])
    return buf.getvalue()


def _inside(path: Path, folder: Path) -> bool:
    try:
        path.resolve().relative_to(folder.resolve())
        return True
    except ValueError:
        return False


def write_parquet(table: pa.Table, path: str | Path, *, overwrite: bool = False, archive: str | Path | None = None,
                  sql: str | None = None) -> Path:
    """Write a result as Parquet, atomically (``lvdc sql --parquet FILE``).

    UTC times are stored as ``timestamp[ns, tz=UTC]``, the query and the archive in the file's
    key-value metadata (``lvdc.query``, ``lvdc.archive``). An existing file is refused unless
    ``overwrite``, and then replaced only if it is a Parquet file; a path inside ``archive`` is
    refused (the archive is only read).

    Raises
    ------
    ArchiveError
        Naming ``path``: it exists, is a folder, is inside the archive, or cannot be written.
    """
    p = Path(path)
    if archive is not None and _inside(p, Path(archive)):
        raise ArchiveError(f"will not write {p}: it is inside the archive {archive}, which lvdc sql only reads")
    if p.is_dir():
        raise ArchiveError(f"cannot write {p}: it is a folder, expected a file name")
    if p.exists():
        if not overwrite:
            raise ArchiveError(f"{p} exists; --overwrite replaces it")
        try:
            with open(p, "rb") as f:
                magic = f.read(4)
        except OSError as exc:
            raise ArchiveError(f"cannot read {p}: {exc.strerror}") from exc
        if magic != b"PAR1":
            raise ArchiveError(f"will not replace {p}: it is not a Parquet file (lvdc replaces only what it "
                               "could have written)")
    t = table
    for i, f in enumerate(t.schema):
        if pa.types.is_timestamp(f.type) and f.type.tz is None:
            t = t.set_column(i, f.name, t.column(i).cast(pa.timestamp(f.type.unit, tz="UTC")))
    meta = {b"lvdc.archive": str(archive).encode()} if archive is not None else {}
    if sql is not None:
        meta[b"lvdc.query"] = sql.encode()
    t = t.replace_schema_metadata({**(t.schema.metadata or {}), **meta})
    with atomic_path(p, errors=(pa.ArrowException,)) as tmp:
        pq.write_table(t, tmp, compression="zstd")
    return p


# ---- the prompt --------------------------------------------------------------------------------


def statement_complete(text: str) -> bool:
    """Whether ``text`` ends a statement: its last character outside quotes and comments is ``;``."""
    last = ""
    i, n = 0, len(text)
    while i < n:
        ch = text[i]
        if ch in "'\"":
            j = text.find(ch, i + 1)
            while j != -1 and j + 1 < n and text[j + 1] == ch:  # a doubled quote stays inside
                j = text.find(ch, j + 2)
            if j == -1:
                return False
            last, i = ch, j + 1
            continue
        if text.startswith("--", i):
            j = text.find("\n", i)
            i = n if j == -1 else j + 1
            continue
        if text.startswith("/*", i):
            j = text.find("*/", i + 2)
            if j == -1:
                return False
            i = j + 2
            continue
        if not ch.isspace():
            last = ch
        i += 1
    return last == ";"

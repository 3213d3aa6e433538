"""``lvdc decode``: station recordings to an archive (Parquet dataset, manifest, optional MCAP).

:func:`build_archive` runs the three passes of :mod:`lvdc.decoders.decode`, streams samples to
the Parquet writers, pairs event words into the events table, collects every issue row, and writes
a manifest whose counts reconcile.

The output folder is lvdc's only if lvdc made it: a folder that is not empty and carries no
``.lvdc-archive`` marker is refused, an archive is replaced only with ``overwrite``, and a folder
that holds or is inside an input is refused, all before anything is written (DESIGN.md,
invariant 6). One decode writes into a folder at a time (an O_EXCL lock file beside it). The
archive is assembled in a temporary folder lvdc names and marks with its process id, then moved
into place, so an interrupted run leaves the old archive or none, and the next run removes the
leftovers of writers that are gone.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import socket
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Callable, Iterable

import numpy as np
import pyarrow as pa

from lvdc import __version__
from lvdc.archive.parquet import (
    EVENT_PAIRS,
    QuarantineWriter,
    SamplesWriter,
    WideWriter,
    atomic_write_text,
    write_table,
)
from lvdc.decoders.decode import PassInfo, SampleBatch, emit_pass, expand_paths, find_duplicates, survey
from lvdc.decoders.station import utc_iso
from lvdc.errors import ArchiveError, LvdcError, RecordingError
from lvdc.telemetry.dictionary import Dictionary
from lvdc.telemetry.names import check_name, safe_name
from lvdc.telemetry.recording import RecordingReader

__all__ = ["build_archive", "build_archive_from_pio", "MARKER", "LOCK_SUFFIX"]

_TS = pa.timestamp("ns", tz="UTC")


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


def _octal9(codes: np.ndarray) -> pa.Array:
    """Codes as 9-digit octal strings (a 26-bit data field is at most 9 octal digits)."""
    if codes.size and (codes.min() < 0 or codes.max() >= 8**9):
        return pa.array(np.char.zfill(np.char.mod("%o", codes), 9), pa.string())
    digits = ((codes[:, None] >> (3 * np.arange(8, -1, -1))) & 7).astype(np.uint8) + ord("0")
    return pa.array(np.ascontiguousarray(digits).view("S9").ravel(), pa.binary()).cast(pa.string())


def _events_table(chunks: list[dict]) -> pa.Table:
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


def _issues_table(rows: list[dict]) -> pa.Table:
    return pa.table({
        "file": pa.array([r["file"] for r in rows], pa.string()),
        "station": pa.array([r["station"] for r in rows], pa.string()),
        "pass_id": pa.array([r["pass_id"] for r in rows], pa.string()),
        "byte_offset": pa.array([r["offset"] for r in rows], pa.int64()),
        "frame": pa.array([r["frame"] for r in rows], pa.int64()),
        "kind": pa.array([r["kind"] for r in rows], pa.string()),
        "detail": pa.array([r["detail"] for r in rows], pa.string()),
        "length": pa.array([r["length"] for r in rows], pa.int64()),
        "raw": pa.array([r["raw"] for r in rows], pa.binary()),
    })


class _EventPairer:
    """Event rows from event words, vectorized per batch (MDD III.J item 6).

    Each identity word (INTW, DINW, DOUTW, SSW, GCVW, TBAW) is paired with the latest time word of
    its kind (INTT, …) received before it in the same pass and after the previous identity word of
    that kind; otherwise its event time is NaN. Time bases, telemetered every cycle (TBN and T(I)),
    become an event at each change of TBN in the merged stream.
    """

    def __init__(self, d: Dictionary):
        self.pairs = [(d[t].id_code, d[i].id_code, kind) for t, i, kind in EVENT_PAIRS if t in d and i in d]
        self.names = {m.id_code: m.name for m in d}
        self.tbn = d["TBN"].id_code if "TBN" in d else -1
        self.t_i = d["T(I)"].id_code if "T(I)" in d else -1
        self.codes = np.array(sorted({c for p in self.pairs for c in p[:2]} | {self.tbn, self.t_i}), np.int64)
        self.carry: dict[tuple[str, int], float] = {}  # (pass, time code) -> unpaired time value
        self.chunks: list[dict] = []
        self.tb: list[tuple] = []

    def add(self, s, pid: str, station: str) -> None:
        sel = np.flatnonzero(np.isin(s.id_code, self.codes))
        if not sel.size:
            return
        sel = sel[np.argsort(s.time_ns[sel], kind="stable")]
        code = s.id_code[sel].astype(np.int64)
        for tc, ic, kind in self.pairs:
            tpos = np.flatnonzero(code == tc)
            ipos = np.flatnonzero(code == ic)
            carry = self.carry.pop((pid, tc), None)
            if ipos.size:
                j = np.searchsorted(tpos, ipos) - 1
                prev_i = np.concatenate(([-1], ipos[:-1]))
                ok = (j >= 0) & (tpos[np.maximum(j, 0)] > prev_i) if tpos.size else np.zeros(ipos.size, bool)
                tev = np.where(ok, s.value[sel][tpos[np.maximum(j, 0)]] if tpos.size else np.nan, np.nan)
                if carry is not None and (not tpos.size or tpos[0] > ipos[0]):
                    tev[0] = carry
                idx = sel[ipos]
                self.chunks.append({
                    "time_ns": s.time_ns[idx], "t_grr_s": s.t_grr_s[idx], "t_event_grr_s": tev,
                    "kind": np.full(idx.size, kind), "name": np.full(idx.size, self.names[ic]),
                    "code": s.data_bits[idx].astype(np.int64), "station": np.full(idx.size, station),
                    "pass_id": np.full(idx.size, pid),
                })
            last_i = ipos[-1] if ipos.size else -1
            if tpos.size and tpos[-1] > last_i:
                self.carry[(pid, tc)] = float(s.value[sel][tpos[-1]])
            elif carry is not None and not ipos.size:
                self.carry[(pid, tc)] = carry
        tb = (code == self.tbn) | (code == self.t_i)
        if tb.any():
            idx = sel[tb]
            self.tb.append((s.t_grr_s[idx], s.time_ns[idx], code[tb], s.value[idx], station, pid))

    def finish(self) -> list[dict]:
        if self.tb:
            t = np.concatenate([c[0] for c in self.tb])
            t_ns = np.concatenate([c[1] for c in self.tb])
            code = np.concatenate([c[2] for c in self.tb])
            val = np.concatenate([c[3] for c in self.tb])
            st = np.concatenate([np.full(c[0].size, c[4]) for c in self.tb])
            pid = np.concatenate([np.full(c[0].size, c[5]) for c in self.tb])
            o = np.argsort(t, kind="stable")
            t, t_ns, code, val, st, pid = t[o], t_ns[o], code[o], val[o], st[o], pid[o]
            isb = code == self.tbn
            bpos = np.flatnonzero(isb)
            bval = val[bpos]
            change = np.concatenate(([True], bval[1:] != bval[:-1])) if bpos.size else np.zeros(0, bool)
            epos = bpos[change]
            ipos = np.flatnonzero(~isb)
            k = np.searchsorted(ipos, epos) - 1
            tev = np.where(k >= 0, val[ipos[np.maximum(k, 0)]] if ipos.size else np.nan, np.nan)
            self.chunks.append({"time_ns": t_ns[epos], "t_grr_s": t[epos], "t_event_grr_s": tev,
                                "kind": np.full(epos.size, "time_base"), "name": np.full(epos.size, "TBN"),
                                "code": val[epos].astype(np.int64), "station": st[epos], "pass_id": pid[epos]})
        return self.chunks


def _coverage(infos: list[PassInfo], grr_ns: int, pid_of: dict) -> tuple[list[dict], list[dict]]:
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


# ---- the output folder: what lvdc may write, replace and clean up (DESIGN.md, invariants 4 and 6) ----

MARKER = ".lvdc-archive"  # written into every archive: lvdc replaces a folder only if it carries this
LOCK_SUFFIX = ".lvdc-lock"  # ".<name>.lvdc-lock" beside the target: one decode writes there at a time
_TMP = ".lvdc-tmp."  # temporary folders lvdc makes (staging, the yaLVDC recording)
_OLD = ".lvdc-old."  # the replaced archive's entries, between the swap and their removal
_WRITER = ".lvdc-writer"  # inside each temporary folder: the process that owns it
# the top-level entries lvdc writes into an archive: only these are replaced (a user's own files stay)
_OURS = (MARKER, "manifest.json", "_dictionary.json", "samples", "received", "quarantine", "groups", "events",
         "issues")


def _owner() -> dict:
    return {"pid": os.getpid(), "host": socket.gethostname(), "lvdc_version": __version__,
            "started_utc": utc_iso(time.time_ns())}


def _read_json(path: Path):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _owner_alive(owner) -> bool:
    """Whether the process that wrote ``owner`` (a dict from :func:`_owner`) may still run. A
    process on another host, or an owner that cannot be read, counts as alive: never remove what
    might be in use."""
    if not isinstance(owner, dict) or not isinstance(owner.get("pid"), int):
        return True
    if owner.get("host") != socket.gethostname():
        return True
    try:
        os.kill(owner["pid"], 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


def _make_tmp_dir(parent: Path, label: str, prefix: str = _TMP) -> Path:
    """A temporary folder lvdc names (``.lvdc-tmp.<label>.<pid>.<random>``) and marks as its own
    (``.lvdc-writer``), so a later run can tell a dead writer's leftover from anything else. Made
    with os.mkdir, so it follows the umask (mkdtemp would make it 0700)."""
    path = parent / f"{prefix}{label}.{os.getpid()}.{secrets.token_hex(4)}"
    os.mkdir(path)
    atomic_write_text(path / _WRITER, json.dumps(_owner()))
    return path


def _remove_leftovers(folder: Path, prefixes: tuple[str, ...]) -> None:
    """Remove the temporary folders and files of dead lvdc writers in ``folder``: folders named
    with one of ``prefixes`` that carry a ``.lvdc-writer`` of a process that is gone, and files
    ``.<name>.<pid>.<random>.lvdc-tmp`` (parquet.temporary_name) of a pid that is gone."""
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return
    for e in entries:
        if e.is_dir(follow_symlinks=False) and e.name.startswith(prefixes):
            owner = _read_json(Path(e.path) / _WRITER)
            if owner is not None and not _owner_alive(owner):
                shutil.rmtree(e.path, ignore_errors=True)
        elif e.is_file(follow_symlinks=False) and e.name.startswith(".") and e.name.endswith(".lvdc-tmp"):
            parts = e.name.rsplit(".", 3)
            if len(parts) == 4 and parts[1].isdigit() and not _owner_alive({"pid": int(parts[1]),
                                                                               "host": socket.gethostname()}):
                Path(e.path).unlink(missing_ok=True)


def _is_archive(path: Path) -> bool:
    """lvdc wrote this folder: its marker, or (archives from before the marker) a manifest with
    ``lvdc_version`` beside ``_dictionary.json``."""
    if (path / MARKER).is_file():
        return True
    m = _read_json(path / "manifest.json")
    return isinstance(m, dict) and "lvdc_version" in m and (path / "_dictionary.json").is_file()


class _Target:
    """The archive folder to write: checked before anything is written, locked while writing,
    assembled in a temporary folder and swapped into place."""

    def __init__(self, out_dir, inputs: Iterable, overwrite: bool):
        self.given = Path(out_dir)
        self.out = Path(os.path.abspath(out_dir))  # "." becomes the folder it names
        self.overwrite = overwrite
        self.inputs = [Path(os.path.realpath(p)) for p in inputs]
        self.staging: Path | None = None
        self.lock: Path | None = None
        self.existed = False
        self.check()

    def check(self) -> None:
        out = self.out
        if out.parent == out:
            raise ArchiveError(f"the archive cannot be the root folder {out}: give a folder to write it in")
        real = Path(os.path.realpath(out))
        for p in self.inputs:
            if real == p or p in real.parents:
                raise ArchiveError(f"output folder {self.given} is inside the input {p}: lvdc never writes into "
                                   "its input; choose a folder outside it")
            if real in p.parents:
                raise ArchiveError(f"output folder {self.given} holds the input {p}: writing the archive there "
                                   "would replace it; choose another folder")
        if os.path.islink(out) and not out.is_dir():  # a dangling link: the rename would replace the link
            raise ArchiveError(f"cannot write the archive {self.given}: it is a symbolic link to nothing")
        for anc in [out, *out.parents]:
            if anc.exists() and not anc.is_dir():
                raise ArchiveError(f"cannot write the archive {self.given}: {anc} is a file, not a folder")
            if anc.exists():
                break
        self.existed = out.is_dir()
        if not self.existed:
            return
        try:
            mine = [e for e in os.listdir(out) if not e.startswith((_TMP, _OLD))]
        except OSError as exc:
            raise ArchiveError(f"cannot write the archive {self.given}: {exc}") from exc
        if not mine:
            return
        if not _is_archive(out):
            shown = ", ".join(sorted(mine)[:5]) + (", ..." if len(mine) > 5 else "")
            raise ArchiveError(f"output folder {self.given} is not empty and is not an lvdc archive (it holds "
                               f"{shown}): expected an empty folder, a new one, or an archive lvdc wrote")
        if not self.overwrite:
            raise ArchiveError(f"output folder {self.given} already holds an lvdc archive: pass overwrite=True "
                               "(lvdc decode --overwrite) to replace it")

    def __enter__(self) -> "_Target":
        try:
            self.out.parent.mkdir(parents=True, exist_ok=True)
            self._lock()
            try:
                _remove_leftovers(self.out.parent, (f"{_TMP}{self.out.name}.", f"{_OLD}{self.out.name}."))
                if self.out.is_dir():
                    _remove_leftovers(self.out, (_TMP, _OLD))
                    stale = self.out / _WRITER  # a swap interrupted after its rename
                    if stale.is_file() and not _owner_alive(_read_json(stale)):
                        stale.unlink()
                self.check()  # again, under the lock: the folder may have changed since
                self.staging = _make_tmp_dir(self.out if self.existed else self.out.parent,
                                             "staging" if self.existed else self.out.name)
            except BaseException:
                self._unlock()
                raise
        except ArchiveError:
            raise
        except OSError as exc:
            raise ArchiveError(f"cannot write the archive {self.given}: {exc}") from exc
        return self

    def _lock(self) -> None:
        self.lock = self.out.parent / f".{self.out.name}{LOCK_SUFFIX}"
        for _ in range(3):
            try:
                fd = os.open(self.lock, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            except FileExistsError:
                holder = _read_json(self.lock)
                if holder is None:  # being written, or left empty by a crash: stale after a minute
                    try:
                        fresh = time.time() - self.lock.stat().st_mtime < 60
                    except FileNotFoundError:
                        continue
                    if fresh:
                        break
                elif _owner_alive(holder):
                    break
                # stale: move it aside under a name of our own (of two takers, one wins the rename),
                # then check that what we moved is still the dead writer's lock
                aside = self.lock.with_name(f"{self.lock.name}.{os.getpid()}.{secrets.token_hex(4)}.stale")
                try:
                    os.rename(self.lock, aside)
                except FileNotFoundError:
                    continue
                moved = _read_json(aside)
                if moved is not None and _owner_alive(moved):  # another taker's fresh lock: put it back
                    try:
                        os.link(aside, self.lock)
                    except OSError:
                        pass
                    aside.unlink(missing_ok=True)
                    break
                aside.unlink(missing_ok=True)
                continue
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(json.dumps(_owner()))
            return
        holder = _read_json(self.lock) or {}
        self.lock = None
        raise ArchiveError(f"another decode is writing to {self.given} (process {holder.get('pid', '?')} on "
                           f"{holder.get('host', '?')}, since {holder.get('started_utc', '?')}): wait for it to "
                           f"finish; if no decode runs, remove {self.out.parent / f'.{self.out.name}{LOCK_SUFFIX}'}")

    def _unlock(self) -> None:
        if self.lock is not None:
            self.lock.unlink(missing_ok=True)
            self.lock = None

    def commit(self) -> None:
        """Move the finished archive into place: a new folder by one rename; into an existing one,
        lvdc's own entries are swapped (marker first, the manifest last), a user's files stay."""
        st, out = self.staging, self.out
        if not self.existed:
            os.rename(st, out)
            (out / _WRITER).unlink(missing_ok=True)
        else:
            old = _make_tmp_dir(out, "swap", prefix=_OLD)
            os.replace(st / MARKER, out / MARKER)
            for name in ("manifest.json",) + _OURS:  # the manifest leaves first: no stale manifest on a half swap
                if name != MARKER and (out / name).exists():
                    os.rename(out / name, old / name)
            for name in sorted(os.listdir(st)):
                if name not in (_WRITER, "manifest.json"):
                    os.rename(st / name, out / name)
            os.rename(st / "manifest.json", out / "manifest.json")
            shutil.rmtree(st, ignore_errors=True)
            shutil.rmtree(old, ignore_errors=True)
        self.staging = None

    def __exit__(self, typ, exc, tb) -> None:
        try:
            if self.staging is not None:  # failed before commit: remove what this run wrote
                shutil.rmtree(self.staging, ignore_errors=True)
                self.staging = None
        finally:
            self._unlock()


def _call_progress(progress):
    """``progress(done, total, step)``, or nothing to call."""
    return progress or (lambda done, total, step: None)


def _issue(file, station, pass_id, kind, detail, offset=0, frame=-1, length=0, raw=b"") -> dict:
    return {"file": str(file), "station": station, "pass_id": pass_id, "offset": offset, "frame": frame,
            "kind": kind, "detail": detail, "length": length, "raw": raw}


def _safe_names(infos: list[PassInfo], mission: str | None) -> tuple[str, dict, dict, list[dict]]:
    """Mission, station and pass id of every pass as names fit to be paths (DESIGN.md, invariant 7).

    A name read from a recording that is not safe is an issue row (kind ``unsafe_name``, naming
    the field) and is replaced by one lvdc makes: mission ``unknown``, station ``unsafe-NN``, pass
    id ``<station>-NN`` (NN the acquisition order)."""
    rows: list[dict] = []
    if mission is None:
        for i in infos:
            m = i.metadata.get("mission")
            if m is None:
                continue
            if safe_name(str(m)) is None or not isinstance(m, str):
                rows.append(_issue(i.path, "", "", "unsafe_name", f"field mission: the recording's metadata names "
                                   f"{_shown(m)}, not a safe name; the archive uses another"))
            elif mission is None:
                mission = m
        mission = mission or "unknown"
    station_of, pid_of, used = {}, {}, set()
    for i in infos:
        st = safe_name(i.station)
        if st is None:
            st = f"unsafe-{i.index:02d}"
            rows.append(_issue(i.path, st, "", "unsafe_name", f"field station: the recording names station "
                               f"{_shown(i.station)}, not a safe name; written as {st}"))
        pid = safe_name(i.pass_id)
        if pid is None or pid == "compressed" or pid in used:
            fallback = f"{st}-{i.index:02d}"
            while fallback in used:
                fallback += "x"
            why = "not a safe name" if pid is None else "reserved or not unique"
            rows.append(_issue(i.path, st, fallback, "unsafe_name", f"field pass_id: {_shown(i.pass_id)} is {why}; "
                               f"written as {fallback}"))
            pid = fallback
        used.add(pid)
        station_of[i.index], pid_of[i.index] = st, pid
    return mission, station_of, pid_of, rows


def _shown(v) -> str:
    r = repr(v)
    return r if len(r) <= 80 else r[:77] + "..."


def build_archive(inputs: Iterable[str | Path], out_dir: str | Path, *, overwrite: bool = False,
                  dictionary: Dictionary | None = None, mcap_path: str | Path | None = None,
                  mission: str | None = None, match_tolerance_s: float | None = None,
                  progress: Callable[[int, int, str], None] | None = None,
                  extra_issues: list[dict] | None = None, source_note: dict | None = None,
                  workers: int = 2) -> dict:
    """Decode recordings (files or directories of ``*.lvdc``) into an archive; returns the manifest.

    ``out_dir`` must be new, empty, or an archive lvdc wrote (replaced only with ``overwrite``);
    it may neither hold nor be inside an input. Anything else is :class:`ArchiveError` before
    anything is written, as is another decode writing there, or a write that fails (the old
    archive, or none, is left). ``mission`` must be a safe name (:class:`UnsafeNameError`).

    ``progress(done_bytes, total_bytes, step)`` is called as the work advances; ``step`` is one of
    ``"surveying"``, ``"matching overlaps"``, ``"decoding"``, ``"compression dumps"``,
    ``"writing MCAP"`` (the bytes count three passes over the input). Unreadable recordings are
    listed in the manifest under ``unreadable`` and skipped; :class:`RecordingError` is raised
    only if none can be read.
    """
    return _build(list(inputs), out_dir, overwrite=overwrite, dictionary=dictionary, mcap_path=mcap_path,
                  mission=mission, match_tolerance_s=match_tolerance_s, progress=progress,
                  extra_issues=extra_issues, source_note=source_note, workers=workers)


def _check_mcap_path(mcap_path, inputs: list, overwrite: bool) -> None:
    p = Path(os.path.realpath(mcap_path))
    for i in inputs:
        i = Path(os.path.realpath(i))
        if p == i or i in p.parents:
            raise ArchiveError(f"MCAP file {mcap_path} would be written into the input {i}: choose another path")
    if p.is_dir():
        raise ArchiveError(f"MCAP path {mcap_path} is a folder: expected a file name")
    if p.exists():
        with open(p, "rb") as f:
            magic = f.read(8)
        if magic != b"\x89MCAP0\r\n":
            raise ArchiveError(f"{mcap_path} exists and is not an MCAP file (it starts {magic!r}): lvdc replaces "
                               "only files it wrote")
        if not overwrite:
            raise ArchiveError(f"MCAP file {mcap_path} exists: pass overwrite=True (lvdc decode --overwrite) to "
                               "replace it")


def _build(inputs: list, out_dir, *, overwrite: bool, dictionary, mcap_path, mission, match_tolerance_s, progress,
           extra_issues, source_note, workers, protect: Iterable = (), time_reference: str = "utc",
           file_alias: dict[str, str] | None = None) -> dict:
    if mission is not None:
        check_name(mission, "mission")  # an option: refused before anything is written
    paths = expand_paths(inputs)
    if not paths:
        raise RecordingError("no recordings given (expected .lvdc files or directories holding them)")
    target = _Target(out_dir, [*inputs, *paths, *protect], overwrite)
    if mcap_path is not None:
        _check_mcap_path(mcap_path, [*inputs, *paths, *protect], overwrite)
    readable, unreadable = [], []
    for p in paths:
        try:
            RecordingReader(p).close()
            readable.append(p)
        except LvdcError as exc:
            unreadable.append({"file": str(p), "error": str(exc)})
    if not readable:
        raise RecordingError("no readable recording: " + "; ".join(u["error"] for u in unreadable))
    report = _call_progress(progress)
    with target:
        try:
            manifest = _decode_into(target, readable, unreadable, report, dictionary=dictionary, mcap_path=mcap_path,
                                    mission=mission, match_tolerance_s=match_tolerance_s,
                                    extra_issues=extra_issues, source_note=source_note, workers=workers,
                                    time_reference=time_reference, file_alias=file_alias or {})
        except LvdcError:
            raise
        except (OSError, pa.ArrowException) as exc:
            raise ArchiveError(f"writing the archive {target.given} failed ({exc}); the folder is as it was "
                               "before this run") from exc
        try:
            target.commit()
        except OSError as exc:
            raise ArchiveError(f"moving the finished archive into {target.given} failed ({exc}); the folder may "
                               "hold part of it: decode again with overwrite=True") from exc
    return manifest


def _decode_into(target: _Target, readable, unreadable, report, *, dictionary, mcap_path, mission,
                 match_tolerance_s, extra_issues, source_note, workers, time_reference, file_alias) -> dict:
    """Decode into the target's staging folder; returns the manifest. ``file_alias`` names, in the
    archive, an input that lvdc made itself (the yaLVDC log's recording) by what it came from."""
    tmp_root = target.staging
    total = 3 * sum(os.path.getsize(p) for p in readable)
    done = [0]
    lock = threading.Lock()
    step = ["surveying"]

    def tick(n: int) -> None:
        with lock:
            done[0] += n
            report(min(done[0], total), total, step[0])

    report(0, total, "surveying")
    infos, d, grr_ns = survey(readable, dictionary, workers=workers, progress=tick)
    mission, station_of, pid_of, name_issues = _safe_names(infos, mission)
    step[0] = "matching overlaps"
    report(min(done[0], total), total, step[0])
    drop, kept = find_duplicates(infos, d, grr_ns, match_tolerance_s=match_tolerance_s)
    tick(total // 3)  # the overlap pass re-reads only overlapping passes: count it as one pass
    step[0] = "decoding"
    report(min(done[0], total), total, step[0])
    dump_codes = np.array([d[n].id_code for n in ("CMPH", "CMPD") if n in d], np.int64)

    def one(info: PassInfo):
        st, pid = station_of[info.index], pid_of[info.index]
        writer = SamplesWriter(tmp_root, mission, info, d, station=st, pass_id=pid)
        received = SamplesWriter(tmp_root, mission, info, d, station=st, pass_id=pid, received=True)
        quarantine = QuarantineWriter(tmp_root, mission, st, pid, file_alias.get(str(info.path), str(info.path)), d)
        wide = WideWriter(tmp_root, mission, info, d, station=st, pass_id=pid)
        events = _EventPairer(d)
        dump_words, batch_issues = [], []
        for batch in emit_pass(info, d, grr_ns, drop, kept, progress=tick):
            received.write(batch, duplicate=batch.duplicate)
            quarantine.write(batch.quarantine)
            batch_issues.extend(batch.issues)
            s = batch.winners()  # samples/ and everything derived keep one copy
            if not len(s):
                continue
            writer.write(s)
            wide.add(s)
            events.add(s, pid, st)
            sel = np.flatnonzero(np.isin(s.id_code, dump_codes))
            if sel.size:
                dump_words.append((s.t_grr_s[sel], s.id_code[sel], s.data_bits[sel], st))
        written = [writer.close(), received.close(), quarantine.close()] + wide.close()
        seen = {(i.offset, i.frame, i.kind, i.detail) for i in batch_issues}
        issues = batch_issues + [i for i in info.issues if (i.offset, i.frame, i.kind, i.detail) not in seen]
        extra = {"received_words": received.rows, "words_quarantined": quarantine.rows, "issues": len(issues)}
        return [str(q.relative_to(tmp_root)) for q in written if q], writer.counts, events, dump_words, issues, extra

    # passes are independent now: decode and write them two at a time (NumPy, numba, Arrow and
    # zstd release the GIL), then merge their events
    if workers > 1 and len(infos) > 1:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            results = list(pool.map(one, infos))
    else:
        results = [one(i) for i in infos]
    files: list[str] = []
    counts = np.zeros(4096, np.int64)
    events = _EventPairer(d)
    dump_words = []
    pass_issues, pass_extra = {}, {}
    for info, (f, c, ev_pass, dw, iss, extra) in zip(infos, results):
        files += f
        counts += c
        events.chunks += ev_pass.chunks
        events.tb += ev_pass.tb
        dump_words += dw
        pass_issues[info.index], pass_extra[info.index] = iss, extra
    step[0] = "compression dumps"
    report(min(done[0], total), total, step[0])
    dumps, compressed_counts = _write_dumps(dump_words, d, tmp_root, mission, grr_ns, files)
    ev = _events_table(events.finish())
    files.append(str(write_table(ev, tmp_root / "events" / f"mission={mission}" / "events.parquet").relative_to(tmp_root)))
    issue_rows = list(name_issues)
    for i in infos:
        st, pid = station_of[i.index], pid_of[i.index]
        for iss in pass_issues[i.index]:
            issue_rows.append(_issue(i.path, st, pid, iss.kind, iss.detail, iss.offset, iss.frame, iss.length, iss.raw))
        if not i.dictionary_match:
            issue_rows.append(_issue(i.path, st, pid, "dictionary", "decoded with an explicitly given dictionary "
                                     "that differs from the one the recording names"))
        if i.station_grr_ns is None:
            issue_rows.append(_issue(i.path, st, pid, "clock", "no TASEC time word received: the station clock "
                                     "offset is assumed zero"))
    issue_rows.extend(extra_issues or [])
    for iss in dumps.issues:
        issue_rows.append(_issue("", "", "", iss["kind"], f"t_grr {iss['t_grr_s']:.3f} s: {iss['detail']}", offset=-1))
    for u in unreadable:
        issue_rows.append(_issue(u["file"], "", "", "unreadable", u["error"]))
    for r in issue_rows:
        r["file"] = file_alias.get(r["file"], r["file"])
    issues_path = tmp_root / "issues" / f"mission={mission}" / "issues.parquet"
    files.append(str(write_table(_issues_table(issue_rows), issues_path).relative_to(tmp_root)))
    cover, gaps = _coverage(infos, grr_ns, pid_of)
    files.append("_dictionary.json")
    manifest = _manifest(infos, d, grr_ns, mission, counts, issue_rows, unreadable, cover, gaps, files,
                         station_of, pid_of, pass_extra)
    for row in manifest["passes"]:
        row["file"] = file_alias.get(row["file"], row["file"])
    manifest["compressed"] = {
        "blocks": len(dumps.blocks), "samples": int(dumps.id_code.size),
        "samples_per_quantity": compressed_counts,
        "incomplete_or_damaged_blocks": len(dumps.issues),
    }
    if time_reference != "utc":
        # no epoch: the time columns count from an origin at the Unix epoch that is no date; grr_utc_ns
        # stays 0 (that origin), not a time of day, so tools that need an integer still find one
        manifest["grr_utc"] = None
    manifest["time_reference"] = time_reference
    if source_note:
        manifest["source"] = source_note
    atomic_write_text(tmp_root / "_dictionary.json", json.dumps(d.to_rows(), indent=1))
    atomic_write_text(tmp_root / MARKER, json.dumps({"lvdc_version": __version__, "what": "an lvdc archive: lvdc "
                                                     "decode may replace the entries it wrote here"}) + "\n")
    atomic_write_text(tmp_root / "manifest.json", json.dumps(manifest, indent=2) + "\n")
    if mcap_path is not None:
        from lvdc.archive.mcap_export import write_mcap

        # written from the finished staging folder, before the swap: if it fails, the old archive stays
        report(total, total, "writing MCAP")
        summary = write_mcap(tmp_root, mcap_path)
        report(total, total, "writing MCAP")
        more = [_mcap_issue(r, mcap_path) for r in (summary.get("issues") or [])] if isinstance(summary, dict) else []
        if more:
            issue_rows.extend(more)
            write_table(_issues_table(issue_rows), issues_path)
            for r in more:
                manifest["issues"][r["kind"]] = manifest["issues"].get(r["kind"], 0) + 1
            if manifest["status"] == "clean":
                manifest["status"] = "anomalies"
        manifest["mcap"] = summary
        atomic_write_text(tmp_root / "manifest.json", json.dumps(manifest, indent=2, default=str) + "\n")
    return manifest


def _mcap_issue(r: dict, mcap_path) -> dict:
    """An issue row from write_mcap's summary (keys of the issues table; missing ones defaulted)."""
    return _issue(r.get("file", str(mcap_path)), r.get("station", ""), r.get("pass_id", ""), r.get("kind", "mcap"),
                  r.get("detail", ""), int(r.get("byte_offset", r.get("offset", -1))), int(r.get("frame", -1)),
                  int(r.get("length", 0)), bytes(r.get("raw", b"") or b""))


def _write_dumps(dump_words, d: Dictionary, root: Path, mission: str, grr_ns: int, files: list[str]):
    """Reassemble the compression dumps and write their samples (source = compressed) per station.

    A reconstructed sample's ``time`` is its tick time; its ``receipt_time`` is the receipt of its
    block's last word when the dump decoder says (``DumpResult.receipt_t_grr_s``), else null."""
    from types import SimpleNamespace

    from lvdc.decoders.decode import SampleBatch
    from lvdc.decoders.dumps import reassemble_dumps

    if dump_words:
        t = np.concatenate([w[0] for w in dump_words])
        ids = np.concatenate([w[1] for w in dump_words])
        bits = np.concatenate([w[2] for w in dump_words])
        st = np.concatenate([np.full(w[0].size, w[3], dtype=object) for w in dump_words])
        names = np.where(ids == d["CMPH"].id_code, "CMPH", "CMPD")
    else:
        t, bits, st, names = np.empty(0), np.empty(0, np.uint32), np.empty(0, object), np.empty(0, str)
    r = reassemble_dumps(t, names, bits, st, d)
    receipt_s = r.receipt_t_grr_s
    counts: dict[str, int] = {}
    for station in sorted(set(r.station.tolist())):
        sel = r.station == station
        info = SimpleNamespace(station=station, index=0, pass_id=f"{station}-dump")
        w = SamplesWriter(root, mission, info, d, stem="compressed")
        t_ns = grr_ns + np.rint(r.t_grr_s[sel] * 1e9).astype(np.int64)
        n = int(sel.sum())
        rx_s = receipt_s[sel]
        known = np.isfinite(rx_s)
        rx_ns = grr_ns + np.rint(np.where(known, rx_s, 0.0) * 1e9).astype(np.int64)
        w.write(SampleBatch(info=info, time_ns=t_ns, t_grr_s=r.t_grr_s[sel], id_code=r.id_code[sel],
                            data_bits=r.raw[sel], value=r.value[sel], quality=np.zeros(n, np.uint8),
                            frame=np.full(n, -1, np.int64), byte_offset=np.full(n, -1, np.int64)),
                source="compressed", receipt_ns=rx_ns, receipt_known=known)
        p = w.close()
        if p:
            files.append(str(p.relative_to(root)))
    for b in r.blocks:
        counts[b["name"]] = counts.get(b["name"], 0) + b["n_samples"]
    return r, counts


def build_archive_from_pio(log_path: str | Path, definitions_path: str | Path, out_dir: str | Path, *,
                           program: str = "AS206RAM", mcap_path: str | Path | None = None,
                           epoch_ns: int | None = None, mission: str | None = None, overwrite: bool = False,
                           progress: Callable[[int, int, str], None] | None = None) -> dict:
    """The same archive from a Virtual AGC yaLVDC PIO log and its definitions TSV.

    The log's telemetry words become one pass (station ``YALV``) timed by the emulator's cycle
    count from ``epoch_ns`` (the GRR instant, ns UTC). Without ``epoch_ns`` the log says nothing
    about the date: the manifest has ``grr_utc: null`` and ``time_reference: "emulator cycles"``,
    and the ``time`` columns count emulator time from the Unix epoch, a stand-in, not a date.
    Unparsable lines are issue rows (kind ``pio_format``, with the line number in ``frame`` and
    the byte offset in the log). The log is converted to a recording in a temporary folder of
    lvdc's own, always removed; the output folder follows :func:`build_archive`'s rules.
    """
    from lvdc.decoders.yalvdc import load_definitions, read_pio_log
    from lvdc.telemetry.recording import RecordingHeader, write_recording
    from lvdc.telemetry.words import pack_telemetry_words

    if mission is not None:
        check_name(mission, "mission")
    protect = [log_path, definitions_path]
    target = _Target(out_dir, protect, overwrite)  # refuse a bad output before reading or writing anything
    d = load_definitions(definitions_path, program)
    log = read_pio_log(log_path, d)
    extra = [_issue(log_path, "YALV", "YALV-00", "pio_format", f"line {i['line']}: {i['detail']}",
                    i["byte_offset"], i["line"], len(i["raw"]), bytes(i["raw"])) for i in log.issues]
    origin_ns = 0 if epoch_ns is None else int(epoch_ns)
    try:
        target.out.parent.mkdir(parents=True, exist_ok=True)
        tmp = _make_tmp_dir(target.out.parent, f"{target.out.name}.pio")
    except OSError as exc:
        raise ArchiveError(f"cannot write the archive {out_dir}: {exc}") from exc
    try:
        rec = tmp / (Path(log_path).stem + ".lvdc")
        meta = {"mission": mission or f"yaLVDC-{program}", "source_log": str(log_path)}
        if epoch_ns is not None:
            meta["grr_utc_ns"] = origin_ns
        h = RecordingHeader(station="YALV", acquisition_ns=origin_ns, dictionary_name=d.name,
                            dictionary_sha256=d.sha256, metadata=meta)
        t_ns = origin_ns + np.rint(log.t_s * 1e9).astype(np.int64)
        words = pack_telemetry_words(log.id_code, log.data_bits)
        if words.size:
            write_recording(rec, h, t_ns, words, start_ns=origin_ns)
        else:
            rec.write_bytes(h.pack())  # a valid recording with no frames (in lvdc's own temporary folder)
        note = {"kind": "yaLVDC PIO log", "log": str(log_path), "definitions": str(definitions_path),
                "program": program, "lines": log.lines, "bytes": log.bytes, "telemetry_words": int(log.id_code.size),
                "mode_register_loads": log.mode_loads, "inputs": log.inputs, "other_io_by_channel": log.other_io,
                "unparsable_lines": len(log.issues), "blank_lines": log.blank}
        note["lines_reconcile"] = (int(log.id_code.size) + log.mode_loads + log.inputs + sum(log.other_io.values())
                                   + len(log.issues) + log.blank) == log.lines
        manifest = _build([rec], out_dir, overwrite=overwrite, dictionary=d, mcap_path=mcap_path,
                          mission=mission or f"yaLVDC-{program}", match_tolerance_s=None, progress=progress,
                          extra_issues=extra, source_note=note, workers=2, protect=protect,
                          time_reference="utc" if epoch_ns is not None else "emulator cycles",
                          file_alias={str(rec): str(log_path)})
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return manifest


def _manifest(infos, d, grr_ns, mission, counts, issue_rows, unreadable, cover, gaps, files, station_of, pid_of,
              pass_extra) -> dict:
    passes = []
    tot = {k: 0 for k in ("bytes_read", "header_bytes", "bytes_in_frames", "bytes_unframed", "frames_good",
                          "frames_bad", "frames_missing", "frames_duplicated", "frames_truncated", "words_read",
                          "samples", "words_quarantined_parity", "words_dropped_duplicate_received",
                          "words_in_duplicate_frames", "words_kept_also_received", "received_words",
                          "words_quarantined")}
    for i in infos:
        st = i.stats
        row = {
            "file": str(i.path), "pass_id": pid_of[i.index], "station": station_of[i.index],
            "acquisition_utc": utc_iso(i.acquisition_ns), "first_frame_utc": utc_iso(i.first_ns),
            "end_utc": utc_iso(i.last_ns), "dictionary_match": i.dictionary_match,
            "clock_offset_ns": i.clock_offset_ns, "clock_spread_ns": i.clock_spread_ns,
            "time_words": i.n_time_words,
            "bytes_read": st["bytes_read"], "header_bytes": st["header_bytes"],
            "bytes_in_frames": st["bytes_in_frames"], "bytes_unframed": st["bytes_unframed"],
            "frames_good": st["frames_good"], "frames_bad": st["frames_bad"], "frames_missing": st["frames_missing"],
            "frames_duplicated": st["frames_duplicated"], "frames_truncated": st["frames_truncated"],
            "sync_losses": st["sync_losses"],
            "words_read": i.words_read, "samples": i.words, "words_quarantined": i.quarantined,
            "words_quarantined_parity": i.parity_quarantined,
            "words_dropped_duplicate_received": i.duplicates_dropped,
            "words_in_duplicate_frames": i.words_in_duplicate_frames,
            "words_kept_also_received": i.duplicates_kept,
            # every word in the pass's received/ file, and those in its quarantine/ file
            "received_words": pass_extra[i.index]["received_words"],
            "words_quarantined": pass_extra[i.index]["words_quarantined"],
            "issues": pass_extra[i.index]["issues"],
        }
        row["bytes_reconcile"] = row["header_bytes"] + row["bytes_in_frames"] + row["bytes_unframed"] == row["bytes_read"]
        row["words_reconcile"] = (row["samples"] + row["words_quarantined"] + row["words_dropped_duplicate_received"]
                                  + row["words_in_duplicate_frames"]) == row["words_read"]
        for k in tot:
            tot[k] += row[k]
        passes.append(row)
    per_q = {m.name: int(counts[m.id_code]) for m in d if counts[m.id_code]}
    unknown = int(counts.sum() - sum(per_q.values()))
    kinds: dict[str, int] = {}
    for r in issue_rows:
        kinds[r["kind"]] = kinds.get(r["kind"], 0) + 1
    anomalies = bool(issue_rows)
    return {
        "lvdc_version": __version__,
        "mission": mission,
        "dictionary": {"name": d.name, "sha256": d.sha256},
        "grr_utc": utc_iso(grr_ns), "grr_utc_ns": grr_ns,
        "passes": passes,
        "totals": tot,
        "reconciles": all(p["bytes_reconcile"] and p["words_reconcile"] for p in passes)
        and tot["samples"] == sum(per_q.values()) + unknown,
        "samples_per_quantity": per_q,
        "samples_unknown_id": unknown,
        "coverage": cover,
        "gaps": gaps,
        "issues": kinds,
        "unreadable": unreadable,
        "status": "unreadable" if unreadable else ("anomalies" if anomalies else "clean"),
        "files": sorted(files),
        "duplicate_rule": "same id and data bits, mission times within the tolerance; the trusted copy wins, "
                          "then the earlier-acquiring pass",
    }

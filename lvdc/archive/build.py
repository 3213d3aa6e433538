"""``lvdc decode``: the archive of a decode (Parquet dataset, manifest, optional MCAP).

Decoding is :class:`lvdc.decoders.pipeline.DecodeSession`'s, end to end (survey, overlaps, per-pass
batches, events, dumps, coverage, issue rows). This module keeps the archive's side: the output
folder's safety, and the writers it calls. :func:`build_archive` hands each pass a sink of Parquet
writers (samples, duplicate copies, quarantine, wide group tables), then writes the compressed dump
samples, the events and issues tables, ``_dictionary.json`` and a manifest whose counts reconcile,
and the MCAP file (``lvdc.archive.mcap_export``).

The output folder is lvdc's only if lvdc made it: a folder that is not empty and carries no
``.lvdc-archive`` marker is refused, an archive is replaced only with ``overwrite``, and a folder
that holds or is inside an input is refused, all before anything is written (DESIGN.md,
invariant 6). One decode writes into a folder at a time (a lock file beside it, held with flock). The
archive is assembled in a temporary folder lvdc names and marks with its process id, then moved
into place, so an interrupted run leaves the old archive or none, and the next run removes the
leftovers of writers that are gone.
"""

from __future__ import annotations

import fcntl
import json
import os
import secrets
import shutil
import socket
import stat
import time
from concurrent.futures import ThreadPoolExecutor
from functools import partial
from pathlib import Path
from typing import Callable, Iterable

import numpy as np
import pyarrow as pa

from lvdc import __version__
from lvdc._files import TEMPORARY_SUFFIX, atomic_write_text, start_sync, sync_at_end
from lvdc._heap import keep_freed_memory
from lvdc.archive.mcap_export import check_layout_path, write_mcap
from lvdc.archive.parquet import (
    QuarantineWriter,
    SamplesWriter,
    SmallPassesWriter,
    WideWriter,
    events_table,
    issues_table,
    write_table,
)
from lvdc.decoders.decode import SampleBatch
from lvdc.decoders.pipeline import DecodeSession, Decoding, PassTarget, recording_sources
from lvdc.decoders.station import utc_iso
from lvdc.errors import ArchiveError, LvdcError
from lvdc.telemetry.dictionary import Dictionary
from lvdc.telemetry.names import check_name
from lvdc.telemetry.recording import Issue

__all__ = ["build_archive", "build_archive_from_pio", "MARKER", "LOCK_SUFFIX"]


# ---- the output folder: what lvdc may write, replace and clean up (DESIGN.md, invariants 4 and 6) ----

MARKER = ".lvdc-archive"  # written into every archive: lvdc replaces a folder only if it carries this
LOCK_SUFFIX = ".lvdc-lock"  # ".<name>.lvdc-lock" beside the target: one decode writes there at a time
_TMP = ".lvdc-tmp."  # temporary folders lvdc makes (staging)
_OLD = ".lvdc-old."  # the replaced archive's entries, between the swap and their removal
_WRITER = ".lvdc-writer"  # inside each temporary folder: the process that owns it
# the top-level entries lvdc writes into an archive: only these are replaced (a user's own files stay)
# ("received" was the name of duplicates/ while it held every word of a pass, in session 3 only)
_OURS = (MARKER, "manifest.json", "_dictionary.json", "samples", "duplicates", "received", "quarantine", "groups",
         "events", "issues")


def _owner() -> dict:
    return {"pid": os.getpid(), "host": socket.gethostname(), "lvdc_version": __version__,
            "started_utc": utc_iso(time.time_ns())}


def _read_json(path: Path):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _read_json_bytes(text: bytes):
    try:
        return json.loads(text.decode("utf-8"))
    except ValueError:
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


_LEFTOVER_IDLE_S = 3600.0


def _remove_leftovers(folder: Path, prefixes: tuple[str, ...]) -> None:
    """Remove the temporary folders and files of dead lvdc writers in ``folder``: folders named
    with one of ``prefixes`` that carry a ``.lvdc-writer`` of a process that is gone, and files
    ``.<name>.<pid>.<random>.lvdc-tmp`` (lvdc._files.temporary_name) of a pid that is gone."""
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return
    for e in entries:
        if e.is_dir(follow_symlinks=False) and e.name.startswith(prefixes):
            owner = _read_json(Path(e.path) / _WRITER)
            if owner is not None and not _owner_alive(owner):
                shutil.rmtree(e.path, ignore_errors=True)
        elif e.is_file(follow_symlinks=False) and e.name.startswith(".") and e.name.endswith(TEMPORARY_SUFFIX):
            # the name holds no host: on a folder shared between machines a live writer elsewhere
            # looks dead here, so only a file nobody has written for an hour is taken for a leftover
            parts = e.name.rsplit(".", 3)
            if len(parts) == 4 and parts[1].isdigit() and not _owner_alive({"pid": int(parts[1]),
                                                                               "host": socket.gethostname()}):
                try:
                    idle_s = time.time() - e.stat(follow_symlinks=False).st_mtime
                except OSError:
                    continue
                if idle_s > _LEFTOVER_IDLE_S:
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
        self._lock_fd: int | None = None  # the open lock file, its flock held while writing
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
        """Take the folder's lock ``.<name>.lvdc-lock``: a file beside the target, held with an
        exclusive ``flock`` for the whole write and naming the holder (pid, host) for the message.
        The kernel drops a dead process's ``flock``, so a stale lock is simply taken (no rename-aside
        of a file another taker may have just made: session 5 found that three takers could leave
        two decodes holding it). Beyond the ``flock``, a lock file that names a live process (an
        lvdc from before this scheme, which holds no ``flock``, or a writer on another host) or
        holds something that is not an lvdc lock is never taken or overwritten."""
        self.lock = self.out.parent / f".{self.out.name}{LOCK_SUFFIX}"
        flags = os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
        for _ in range(5):
            try:
                fd = os.open(self.lock, flags, 0o666)
            except OSError as exc:
                self.lock = None
                raise ArchiveError(f"cannot take the lock for {self.given}: {exc} (expected a file lvdc writes, "
                                   "or nothing)") from exc
            try:
                st = os.fstat(fd)
                if not stat.S_ISREG(st.st_mode):
                    raise ArchiveError(f"cannot take the lock for {self.given}: {self.lock} is not a regular file")
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    break  # a live decode holds it
                try:
                    now = os.stat(self.lock, follow_symlinks=False)
                except FileNotFoundError:
                    now = None
                if now is None or (now.st_dev, now.st_ino) != (st.st_dev, st.st_ino):
                    os.close(fd)  # its holder removed it as we opened it: take the new one
                    fd = -1
                    continue
                text = os.read(fd, 4096)
                holder = _read_json_bytes(text)
                if text.strip() and (holder is None or _owner_alive(holder)):
                    break  # a live writer that holds no flock, or not lvdc's: never overwrite it
                os.ftruncate(fd, 0)
                os.pwrite(fd, json.dumps(_owner()).encode("utf-8"), 0)
                self._lock_fd, fd = fd, -1
                return
            except ArchiveError:
                self.lock = None
                raise
            finally:
                if fd >= 0:
                    os.close(fd)
        holder = _read_json(self.lock) or {}
        self.lock = None
        raise ArchiveError(f"another decode is writing to {self.given} (process {holder.get('pid', '?')} on "
                           f"{holder.get('host', '?')}, since {holder.get('started_utc', '?')}): wait for it to "
                           f"finish; if no decode runs, remove {self.out.parent / f'.{self.out.name}{LOCK_SUFFIX}'}")

    def _unlock(self) -> None:
        """Remove the lock while still holding its ``flock`` (a taker that opened it meanwhile sees
        that the file it locked is no longer the lock, and opens the new one), then release."""
        if self.lock is not None:
            self.lock.unlink(missing_ok=True)
            self.lock = None
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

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


def build_archive(inputs: Iterable[str | Path], out_dir: str | Path, *, overwrite: bool = False,
                  dictionary: Dictionary | None = None, mcap_path: str | Path | None = None,
                  mission: str | None = None, match_tolerance_s: float | None = None,
                  progress: Callable[[int, int, str], None] | None = None,
                  extra_issues: list[Issue] | None = None, source_note: dict | None = None,
                  workers: int = 2, scheduler: str | None = None) -> dict:
    """Decode recordings (files or directories of ``*.lvdc``, or recordings as ``bytes``) into an
    archive (:class:`lvdc.decoders.pipeline.DecodeSession`, then the writers); returns the manifest.

    ``out_dir`` must be new, empty, or an archive lvdc wrote (replaced only with ``overwrite``);
    it may neither hold nor be inside an input. Anything else is :class:`ArchiveError` before
    anything is written, as is another decode writing there, or a write that fails (the old
    archive, or none, is left). ``mission`` must be a safe name (:class:`UnsafeNameError`).

    ``progress(done_bytes, total_bytes, step)`` is called as the work advances; ``step`` is one of
    ``"surveying"``, ``"matching overlaps"``, ``"decoding"``, ``"compression dumps"``,
    ``"writing MCAP"`` (the bytes count three passes over the input). Unreadable recordings are
    listed in the manifest under ``unreadable`` and skipped; :class:`RecordingError` is raised
    only if none can be read.

    With ``scheduler`` (a Dask scheduler's address) the per-recording work runs as tasks on that
    cluster (:mod:`lvdc.decoders.engine`; the workers must see the inputs and ``out_dir`` at the
    same paths), giving the same archive as a local decode.
    """
    if mission is not None:
        check_name(mission, "mission")  # an option: refused before anything is written
    inputs = list(inputs)
    sources = recording_sources(inputs)
    files = [p for p in [*inputs, *sources] if isinstance(p, (str, Path))]  # not the recordings given as bytes
    target = _Target(out_dir, files, overwrite)
    if mcap_path is not None:
        _check_mcap_path(mcap_path, files, overwrite)
    if scheduler is None:
        session = DecodeSession(sources, dictionary, mission=mission, match_tolerance_s=match_tolerance_s,
                                workers=workers, progress=progress, extra_issues=extra_issues or (),
                                source_note=source_note)
        return _build(session, target, mcap_path, _call_progress(progress))
    from lvdc.decoders.engine import dask_mapper

    with dask_mapper(scheduler) as mapper:
        session = DecodeSession(sources, dictionary, mission=mission, match_tolerance_s=match_tolerance_s,
                                workers=workers, progress=progress, extra_issues=extra_issues or (),
                                source_note=source_note, mapper=mapper)
        return _build(session, target, mcap_path, _call_progress(progress))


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
    check_layout_path(mcap_path)  # the Foxglove layout beside it: refused now, not after the decode



class _PassWriters:
    """One pass's Parquet writers: the sink its batches go to (:class:`lvdc.decoders.pipeline.PassSink`).
    Its wide tables of few rows are handed back, not written (:data:`lvdc.archive.parquet.SMALL_PASS_ROWS`):
    :func:`_write` writes them per station once every pass is done."""

    def __init__(self, root: Path, target: PassTarget):
        self.root = root
        info, d, mission, station, pass_id = target.info, target.dictionary, target.mission, target.station, \
            target.pass_id
        self.samples = SamplesWriter(root, mission, info, d, station=station, pass_id=pass_id)
        # made at the pass's first losing copy: most passes have none (issue 17, per-pass overhead)
        self.duplicates: SamplesWriter | None = None
        self._make_duplicates = partial(SamplesWriter, root, mission, info, d, station=station, pass_id=pass_id,
                                        duplicates=True)
        self.quarantine = QuarantineWriter(root, mission, station, pass_id, info.file, d)
        self.wide = WideWriter(root, mission, info, d, station=station, pass_id=pass_id, hand_over_small=True)

    def write(self, batch: SampleBatch, samples: SampleBatch) -> None:
        if batch.duplicate.any():
            if self.duplicates is None:
                self.duplicates = self._make_duplicates()
            self.duplicates.write(batch.losers())
        self.quarantine.write(batch.quarantine)
        if len(samples):
            self.samples.write(samples)
            self.wide.add(samples)

    def close(self) -> tuple[list[str], np.ndarray, dict, dict]:
        """``(files written, samples per id code, the pass's manifest counts, its small wide tables)``."""
        dup = self.duplicates
        written = [self.samples.close(), dup and dup.close(), self.quarantine.close()] + self.wide.close()
        files = [str(q.relative_to(self.root)) for q in written if q]
        # a pass's received words: its samples/ file and its duplicates/ file together
        return files, self.samples.counts, {"received_words": self.samples.rows + (dup.rows if dup else 0),
                                            "words_quarantined": self.quarantine.rows}, self.wide.small


def _build(session: DecodeSession, target: _Target, mcap_path, report) -> dict:
    with target:
        try:
            # the staging folder is synced once, before it is moved into place (lvdc._files.sync_at_end)
            # freed batch arrays reused, not faulted in anew each batch (lvdc._heap, issue 17)
            with sync_at_end(target.staging), keep_freed_memory():
                manifest = _write(session, target.staging, mcap_path, report)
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


def _write(session: DecodeSession, root: Path, mcap_path, report) -> dict:
    """Decode into the staging folder ``root``: the session's passes into their writers, then
    everything else it decoded; returns the manifest."""
    # a partial of a top-level class, not a lambda: a cluster's worker makes the sink (lvdc.decoders.engine)
    r: Decoding = session.run(partial(_PassWriters, root))
    # the passes' files are written: they go to the disk while the rest is built (issue 17; on an
    # error the thread ends by itself: the flush is harmless, the staging folder is removed anyway)
    flushing = start_sync(root)
    d, mission, grr_ns, infos = r.dictionary, r.mission, r.grr_ns, r.passes
    files: list[str] = []
    counts = np.zeros(4096, np.int64)
    pass_extra = {}
    small: dict[str, SmallPassesWriter] = {}  # station -> its small passes' wide tables
    # in acquisition order (then pass id), whatever order the passes finished in
    for info in sorted(infos, key=lambda i: (i.acquisition_ns, r.pass_id_of[i.index])):
        f, c, extra, small_wide = r.sink_results[info.index]
        files += f
        counts += c
        pass_extra[info.index] = {**extra, "issues": r.pass_issue_counts[info.index]}
        if small_wide:
            st = r.station_of[info.index]
            if st not in small:
                small[st] = SmallPassesWriter(root, mission, st, d)
            small[st].add(small_wide)
        r.sink_results[info.index] = None  # the rows are the writer's now: freed as it writes them
    # the stations' files are independent: written side by side (Arrow encodes without the GIL)
    with ThreadPoolExecutor(max(1, min(session.workers, len(small)))) as pool:
        for written in pool.map(SmallPassesWriter.close, [small[st] for st in sorted(small)]):
            files += [str(p.relative_to(root)) for p in written]
    for ds in r.dump_samples:
        w = SamplesWriter(root, mission, ds.batch.info, d, stem="compressed")
        w.write(ds.batch, source="compressed", receipt_known=ds.receipt_known)
        p = w.close()
        if p:
            files.append(str(p.relative_to(root)))
    ev = events_table(r.events)
    files.append(str(write_table(ev, root / "events" / f"mission={mission}" / "events.parquet").relative_to(root)))
    issue_rows = list(r.issues)
    issues_path = root / "issues" / f"mission={mission}" / "issues.parquet"
    files.append(str(write_table(issues_table(issue_rows), issues_path).relative_to(root)))
    files.append("_dictionary.json")
    manifest = _manifest(infos, d, grr_ns, mission, counts, issue_rows, r.unreadable, r.coverage, r.gaps, files,
                         r.station_of, r.pass_id_of, pass_extra)
    manifest["compressed"] = {
        "blocks": len(r.dumps.blocks), "samples": int(r.dumps.id_code.size),
        "samples_per_quantity": r.compressed_counts,
        "incomplete_or_damaged_blocks": len(r.dumps.issues),
    }
    if r.time_reference != "utc":
        # no epoch: the time columns count from an origin at the Unix epoch that is no date; grr_utc_ns
        # stays 0 (that origin), not a time of day, so tools that need an integer still find one
        manifest["grr_utc"] = None
    manifest["time_reference"] = r.time_reference
    if r.source_note:
        manifest["source"] = r.source_note
    atomic_write_text(root / "_dictionary.json", json.dumps(d.to_rows(), indent=1))
    atomic_write_text(root / MARKER, json.dumps({"lvdc_version": __version__, "what": "an lvdc archive: lvdc "
                                                 "decode may replace the entries it wrote here"}) + "\n")
    atomic_write_text(root / "manifest.json", json.dumps(manifest, indent=2) + "\n")
    if mcap_path is not None:
        # written from the finished staging folder, before the swap: if it fails, the old archive stays
        total = session.total_bytes
        report(total, total, "writing MCAP")
        summary = write_mcap(root, mcap_path)
        report(total, total, "writing MCAP")
        more = [_mcap_issue(row, mcap_path) for row in (summary.get("issues") or [])] if isinstance(summary, dict) \
            else []
        if more:
            issue_rows.extend(more)
            write_table(issues_table(issue_rows), issues_path)
            for row in more:
                manifest["issues"][row.kind] = manifest["issues"].get(row.kind, 0) + 1
            if manifest["status"] == "clean":
                manifest["status"] = "anomalies"
        manifest["mcap"] = summary
        atomic_write_text(root / "manifest.json", json.dumps(manifest, indent=2, default=str) + "\n")
    flushing.join()
    return manifest


def _mcap_issue(r: dict, mcap_path) -> Issue:
    """An issue row from write_mcap's summary (a dict with the issues table's keys; missing ones
    defaulted): the one place the MCAP exporter's rows become :class:`Issue` rows."""
    return Issue(int(r.get("byte_offset", r.get("offset", -1))), int(r.get("frame", -1)), r.get("kind", "mcap"),
                 r.get("detail", ""), int(r.get("length", 0)), bytes(r.get("raw", b"") or b""),
                 file=str(r.get("file", str(mcap_path))), station=r.get("station", ""), pass_id=r.get("pass_id", ""))


def build_archive_from_pio(log_path: str | Path, definitions_path: str | Path, out_dir: str | Path, *,
                           program: str = "AS206RAM", mcap_path: str | Path | None = None,
                           epoch_ns: int | None = None, mission: str | None = None, overwrite: bool = False,
                           progress: Callable[[int, int, str], None] | None = None) -> dict:
    """The same archive from a Virtual AGC yaLVDC PIO log and its definitions TSV
    (:meth:`lvdc.decoders.pipeline.DecodeSession.from_pio`).

    The log's telemetry words become one pass (station ``YALV``) timed by the emulator's cycle
    count from ``epoch_ns`` (the GRR instant, ns UTC). Without ``epoch_ns`` the log says nothing
    about the date: the manifest has ``grr_utc: null`` and ``time_reference: "emulator cycles"``,
    and the ``time`` columns count emulator time from the Unix epoch, a stand-in, not a date.
    Unparsable lines are issue rows (kind ``pio_format``, with the line number in ``frame`` and
    the byte offset in the log). The log is read in memory (no file is written beside it); the
    output folder follows :func:`build_archive`'s rules.
    """
    if mission is not None:
        check_name(mission, "mission")
    protect = [log_path, definitions_path]
    target = _Target(out_dir, protect, overwrite)  # refuse a bad output before reading or writing anything
    session = DecodeSession.from_pio(log_path, definitions_path, program=program, epoch_ns=epoch_ns, mission=mission,
                                     workers=2, progress=progress)
    if mcap_path is not None:
        _check_mcap_path(mcap_path, protect, overwrite)
    return _build(session, target, mcap_path, _call_progress(progress))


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
            "file": i.file, "pass_id": pid_of[i.index], "station": station_of[i.index],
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
            # the pass's received words (its samples/ and duplicates/ files), and its quarantine/ file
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
        kinds[r.kind] = kinds.get(r.kind, 0) + 1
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

"""``lvdc decode``: station recordings to an archive (Parquet dataset, manifest, optional MCAP).

:func:`build_archive` runs the three passes of :mod:`lvdc.decoders.decode`, streams samples to
the Parquet writers, pairs event words into the events table, collects every issue row, and writes
a manifest whose counts reconcile. The archive is assembled in a temporary directory beside the
target and renamed into place when complete.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Callable, Iterable

import numpy as np
import pyarrow as pa

from lvdc import __version__
from lvdc.archive.parquet import EVENT_PAIRS, SamplesWriter, WideWriter, atomic_write_text, write_table
from lvdc.decoders.decode import PassInfo, emit_pass, expand_paths, find_duplicates, survey
from lvdc.decoders.station import utc_iso
from lvdc.errors import LvdcError, RecordingError
from lvdc.telemetry.dictionary import Dictionary
from lvdc.telemetry.recording import RecordingReader

__all__ = ["build_archive"]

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

    def add(self, s) -> None:
        sel = np.flatnonzero(np.isin(s.id_code, self.codes))
        if not sel.size:
            return
        sel = sel[np.argsort(s.time_ns[sel], kind="stable")]
        code = s.id_code[sel].astype(np.int64)
        pid, station = s.info.pass_id, s.info.station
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


def _coverage(infos: list[PassInfo], grr_ns: int) -> tuple[list[dict], list[dict]]:
    spans = sorted(((i.first_ns - i.clock_offset_ns - grr_ns) / 1e9, (i.last_ns - i.clock_offset_ns - grr_ns) / 1e9,
                    i.pass_id) for i in infos if i.first_ns is not None)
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


def build_archive(inputs: Iterable[str | Path], out_dir: str | Path, *, dictionary: Dictionary | None = None,
                  mcap_path: str | Path | None = None, mission: str | None = None,
                  match_tolerance_s: float | None = None,
                  progress: Callable[[int, int], None] | None = None,
                  extra_issues: list[dict] | None = None, source_note: dict | None = None,
                  workers: int = 2) -> dict:
    """Decode recordings (files or directories of ``*.lvdc``) into an archive; returns the manifest.

    ``progress(done_bytes, total_bytes)`` is called as recordings are read (three passes, so the
    total is three times the input size). Unreadable recordings are listed in the manifest under
    ``unreadable`` and skipped; :class:`RecordingError` is raised only if none can be read.
    """
    paths = expand_paths(inputs)
    if not paths:
        raise RecordingError("no recordings given (expected .lvdc files or directories holding them)")
    out = Path(out_dir)
    readable, unreadable = [], []
    for p in paths:
        try:
            RecordingReader(p).close()
            readable.append(p)
        except LvdcError as exc:
            unreadable.append({"file": str(p), "error": str(exc)})
    if not readable:
        raise RecordingError("no readable recording: " + "; ".join(u["error"] for u in unreadable))
    total = 3 * sum(os.path.getsize(p) for p in readable)
    done = [0]
    lock = threading.Lock()

    def tick(n: int) -> None:
        with lock:
            done[0] += n
            if progress:
                progress(min(done[0], total), total)

    infos, d, grr_ns = survey(readable, dictionary, progress=tick, workers=workers)
    mission = mission or next((str(i.metadata["mission"]) for i in infos if i.metadata.get("mission")), "unknown")
    drop, kept = find_duplicates(infos, d, grr_ns, match_tolerance_s=match_tolerance_s)
    tick(total // 3)  # the overlap pass re-reads only overlapping passes: count it as one pass

    out.parent.mkdir(parents=True, exist_ok=True)
    tmp_root = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    dump_codes = np.array([d[n].id_code for n in ("CMPH", "CMPD") if n in d], np.int64)
    try:
        def one(info: PassInfo):
            writer = SamplesWriter(tmp_root, mission, info, d)
            wide = WideWriter(tmp_root, mission, info, d)
            events = _EventPairer(d)
            dump_words = []
            pass_issues = list(info.issues)  # the pass's own rows, then the reader's, batch by batch
            for batch in emit_pass(info, d, grr_ns, drop, kept, progress=tick):
                pass_issues.extend(batch.issues)
                batch = batch.winners()  # losing copies of words another pass received are not samples
                if not len(batch):
                    continue
                writer.write(batch)
                wide.add(batch)
                events.add(batch)
                sel = np.flatnonzero(np.isin(batch.id_code, dump_codes))
                if sel.size:
                    dump_words.append((batch.t_grr_s[sel], batch.id_code[sel], batch.data_bits[sel], info.station))
            info.issues = pass_issues
            written = [writer.close()] + wide.close()
            return [str(q.relative_to(tmp_root)) for q in written if q], writer.counts, events, dump_words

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
        for f, c, ev_pass, dw in results:
            files += f
            counts += c
            events.chunks += ev_pass.chunks
            events.tb += ev_pass.tb
            dump_words += dw
        dumps, compressed_counts = _write_dumps(dump_words, d, tmp_root, mission, grr_ns, files)
        ev = _events_table(events.finish())
        files.append(str(write_table(ev, tmp_root / "events" / f"mission={mission}" / "events.parquet").relative_to(tmp_root)))
        issue_rows = []
        for i in infos:
            for iss in i.issues:
                issue_rows.append({"file": str(i.path), "station": i.station, "pass_id": i.pass_id, "offset": iss.offset,
                                   "frame": iss.frame, "kind": iss.kind, "detail": iss.detail, "length": iss.length,
                                   "raw": iss.raw})
            if not i.dictionary_match:
                issue_rows.append({"file": str(i.path), "station": i.station, "pass_id": i.pass_id, "offset": 0,
                                   "frame": -1, "kind": "dictionary", "detail": "decoded with an explicitly given "
                                   "dictionary that differs from the one the recording names", "length": 0, "raw": b""})
            if i.station_grr_ns is None:
                issue_rows.append({"file": str(i.path), "station": i.station, "pass_id": i.pass_id, "offset": 0,
                                   "frame": -1, "kind": "clock", "detail": "no TASEC time word received: the "
                                   "station clock offset is assumed zero", "length": 0, "raw": b""})
        issue_rows.extend(extra_issues or [])
        for iss in dumps.issues:
            issue_rows.append({"file": "", "station": "", "pass_id": "", "offset": -1, "frame": -1, "kind": iss["kind"],
                               "detail": f"t_grr {iss['t_grr_s']:.3f} s: {iss['detail']}", "length": 0, "raw": b""})
        for u in unreadable:
            issue_rows.append({"file": u["file"], "station": "", "pass_id": "", "offset": 0, "frame": -1,
                               "kind": "unreadable", "detail": u["error"], "length": 0, "raw": b""})
        files.append(str(write_table(_issues_table(issue_rows), tmp_root / "issues" / f"mission={mission}"
                                     / "issues.parquet").relative_to(tmp_root)))
        cover, gaps = _coverage(infos, grr_ns)
        manifest = _manifest(infos, d, grr_ns, mission, counts, issue_rows, unreadable, cover, gaps, files)
        manifest["compressed"] = {
            "blocks": len(dumps.blocks), "samples": int(dumps.id_code.size),
            "samples_per_quantity": compressed_counts,
            "incomplete_or_damaged_blocks": len(dumps.issues),
        }
        if source_note:
            manifest["source"] = source_note
        atomic_write_text(tmp_root / "_dictionary.json", json.dumps(d.to_rows(), indent=1))
        atomic_write_text(tmp_root / "manifest.json", json.dumps(manifest, indent=2) + "\n")
        if out.exists():
            old = out.with_name(f".{out.name}.old")
            if old.exists():
                shutil.rmtree(old)
            os.replace(out, old)
            os.replace(tmp_root, out)
            shutil.rmtree(old)
        else:
            os.replace(tmp_root, out)
    except BaseException:
        shutil.rmtree(tmp_root, ignore_errors=True)
        raise
    if mcap_path is not None:
        from lvdc.archive.mcap_export import write_mcap

        manifest["mcap"] = write_mcap(out, mcap_path)
        atomic_write_text(out / "manifest.json", json.dumps(manifest, indent=2) + "\n")
    return manifest


def _write_dumps(dump_words, d: Dictionary, root: Path, mission: str, grr_ns: int, files: list[str]):
    """Reassemble the compression dumps and write their samples (source = compressed) per station."""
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
    counts: dict[str, int] = {}
    for station in sorted(set(r.station.tolist())):
        sel = r.station == station
        info = SimpleNamespace(station=station, index=0, pass_id=f"{station}-dump")
        w = SamplesWriter(root, mission, info, d, stem="compressed")
        t_ns = grr_ns + np.rint(r.t_grr_s[sel] * 1e9).astype(np.int64)
        n = int(sel.sum())
        w.write(SampleBatch(info=info, time_ns=t_ns, t_grr_s=r.t_grr_s[sel], id_code=r.id_code[sel],
                            data_bits=r.raw[sel], value=r.value[sel], quality=np.zeros(n, np.uint8),
                            frame=np.full(n, -1, np.int64), byte_offset=np.full(n, -1, np.int64)),
                source="compressed")
        p = w.close()
        if p:
            files.append(str(p.relative_to(root)))
    for b in r.blocks:
        counts[b["name"]] = counts.get(b["name"], 0) + b["n_samples"]
    return r, counts


def build_archive_from_pio(log_path: str | Path, definitions_path: str | Path, out_dir: str | Path, *,
                           program: str = "AS206RAM", mcap_path: str | Path | None = None,
                           epoch_ns: int = 0, mission: str | None = None) -> dict:
    """The same archive from a Virtual AGC yaLVDC PIO log and its definitions TSV.

    The log's telemetry words become one pass (station ``YALV``) timed from ``epoch_ns`` plus the
    emulator's cycle count; its unparsable lines are issue rows (kind ``pio_format``, with the line
    number in ``frame`` and the byte offset in the log).
    """
    from lvdc.decoders.yalvdc import load_definitions, read_pio_log
    from lvdc.telemetry.recording import RecordingHeader, write_recording
    from lvdc.telemetry.words import pack_telemetry_words

    d = load_definitions(definitions_path, program)
    log = read_pio_log(log_path, d)
    extra = [{"file": str(log_path), "station": "YALV", "pass_id": "YALV-00", "offset": i["byte_offset"],
              "frame": i["line"], "kind": "pio_format", "detail": f"line {i['line']}: {i['detail']}",
              "length": len(i["raw"]), "raw": bytes(i["raw"])} for i in log.issues]
    out = Path(out_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=".pio-", dir=out.parent) as tmp:
        rec = Path(tmp) / (Path(log_path).stem + ".lvdc")
        h = RecordingHeader(station="YALV", acquisition_ns=epoch_ns, dictionary_name=d.name, dictionary_sha256=d.sha256,
                            metadata={"mission": mission or f"yaLVDC-{program}", "source_log": str(log_path)})
        t_ns = epoch_ns + np.rint(log.t_s * 1e9).astype(np.int64)
        words = pack_telemetry_words(log.id_code, log.data_bits)
        if words.size:
            write_recording(rec, h, t_ns, words, start_ns=epoch_ns)
        else:
            rec.write_bytes(h.pack())  # a valid recording with no frames
        note = {"kind": "yaLVDC PIO log", "log": str(log_path), "definitions": str(definitions_path),
                "program": program, "lines": log.lines, "bytes": log.bytes, "telemetry_words": int(log.id_code.size),
                "mode_register_loads": log.mode_loads, "inputs": log.inputs, "other_io_by_channel": log.other_io,
                "unparsable_lines": len(log.issues), "blank_lines": log.blank}
        note["lines_reconcile"] = (int(log.id_code.size) + log.mode_loads + log.inputs + sum(log.other_io.values())
                                   + len(log.issues) + log.blank) == log.lines
        manifest = build_archive([rec], out, dictionary=d, mcap_path=mcap_path, mission=mission or f"yaLVDC-{program}",
                                 extra_issues=extra, source_note=note)
    return manifest


def _manifest(infos, d, grr_ns, mission, counts, issue_rows, unreadable, cover, gaps, files) -> dict:
    passes = []
    tot = {k: 0 for k in ("bytes_read", "header_bytes", "bytes_in_frames", "bytes_unframed", "frames_good",
                          "frames_bad", "frames_missing", "frames_duplicated", "frames_truncated", "words_read",
                          "samples", "words_quarantined", "words_quarantined_parity", "words_dropped_duplicate_received",
                          "words_in_duplicate_frames", "words_kept_also_received")}
    for i in infos:
        st = i.stats
        row = {
            "file": str(i.path), "pass_id": i.pass_id, "station": i.station,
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
            "issues": len(i.issues),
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

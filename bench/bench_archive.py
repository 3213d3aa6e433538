"""Benchmark: decode + Parquet export of station recordings holding 50 million words (issues 7, 17).

    python bench/bench_archive.py [--words 50000000] [--passes 10] [--workers 2] [--tiny 1000] [--overlap 10000]

Writes ``--passes`` recordings (every slot filled with telemetry cycles: BTC, each periodic word
of the SA-203 dictionary, ETC; random data bits, except TASEC, which carries its own send time so
the clock survey is real), then, in the same run and each in a child process, runs
``build_archive`` with ``--workers`` and with 1 worker, and the floor: one read of every
recording + ``np.frombuffer`` + a shift/mask pass to the words (bench/bench_decode.py's baseline,
nothing checked or decoded). It prints words per second end to end (wall) and in CPU terms (the
machine is shared: words over CPU seconds / cores, the rate if the cores were ours), the ratios
between them, the child's peak resident memory, and the Parquet encoding share: the CPU time
spent inside pyarrow's Parquet writers (write_table, close, timed on the calling thread: the
writers encode there) over the child's CPU time, the rest being reading, decoding and shaping
the tables. Targets (2-core machine): >= 8 M words/s with 2 workers (issue 17; 5 before), peak
memory < 1.5 GB. ``--repeat N`` runs the three N times, interleaved, and reports the best of each.

``--tiny N`` (issue 17, per-pass overhead): N recordings of 10 frames each into one archive, in ms
per pass, wall and CPU (target < 5 ms), with the Parquet files a pass writes and their share.
``--overlap P`` (issue 17, overlap detection): the pairs of P passes'
spans, each overlapping the next, found by ``overlapping_pairs`` (the sweep ``find_duplicates``
uses) beside the all-pairs loop it replaced, measured in the same run (target < 1 s at 10,000).
Give 0 to skip a part.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from lvdc.telemetry.dictionary import default_dictionary  # noqa: E402
from lvdc.telemetry.recording import RecordingHeader, RecordingWriter  # noqa: E402
from lvdc.telemetry.words import pack_telemetry_words  # noqa: E402

GRR_NS = -110_192_812_000_000_000
# dense slots at 100 us: a 50 M word test stays inside TASEC's B15 range (9 h) without wrapping
WORD_PERIOD_NS = 100_000


def make(dirpath: Path, n_words: int, passes: int, slots: int = 64) -> None:
    d = default_dictionary()
    rng = np.random.default_rng(0)
    tasec = d["TASEC"]
    per_pass = n_words // passes
    periodic = [m.id_code for m in d if m.rate_hz > 0 and m.name not in ("BTC", "ETC")]
    cycle = np.array([d["BTC"].id_code] + periodic + [d["ETC"].id_code], dtype=np.uint16)
    for k in range(passes):
        h = RecordingHeader(station=("BDA", "CYI", "CRO", "HAW", "GYM")[k % 5], acquisition_ns=0,
                            dictionary_name=d.name, dictionary_sha256=d.sha256, slots_per_frame=slots,
                            word_period_ns=WORD_PERIOD_NS, metadata={"mission": "BENCH", "grr_utc_ns": GRR_NS})
        t0_ns = GRR_NS + k * (per_pass // slots + 10) * h.frame_period_ns  # passes back to back, no overlap
        h = RecordingHeader(station=h.station, acquisition_ns=t0_ns, dictionary_name=d.name,
                            dictionary_sha256=d.sha256, slots_per_frame=slots, word_period_ns=WORD_PERIOD_NS,
                            metadata=h.metadata)
        n_frames = per_pass // slots
        with RecordingWriter(dirpath / f"pass{k:02d}.lvdc", h) as w:
            for f0 in range(0, n_frames, 20_000):
                nf = min(20_000, n_frames - f0)
                ids = np.resize(cycle, nf * slots)  # telemetry cycles: BTC, the periodic words, ETC
                bits = rng.integers(0, 2**26, nf * slots).astype(np.uint32)
                counter = np.arange(f0, f0 + nf, dtype=np.uint32)
                times = t0_ns + counter.astype(np.int64) * h.frame_period_ns
                slot_t = (np.repeat(times, slots) + np.tile(np.arange(slots), nf) * h.word_period_ns - GRR_NS) / 1e9
                is_t = ids == tasec.id_code
                bits[is_t], _ = tasec.encode(slot_t[is_t] % 32000)
                w.write_frames(counter, times, pack_telemetry_words(ids, bits).reshape(nf, slots))


FLOOR = r"""
import json, sys, time
from pathlib import Path
sys.path.insert(0, sys.argv[2])
sys.path.insert(0, sys.argv[2] + "/bench")
from bench_decode import floor_pass
t0, c0 = time.perf_counter(), time.process_time()
n = sum(floor_pass(p)[0] for p in sorted(Path(sys.argv[1]).glob("*.lvdc")))
print(json.dumps({"seconds": time.perf_counter() - t0, "cpu": time.process_time() - c0, "words": n}))
"""

CHILD = r"""
import json, resource, sys, threading, time
sys.path.insert(0, sys.argv[3])
import pyarrow.parquet as pq
from lvdc.archive.build import build_archive
enc = [0.0]
lock = threading.Lock()
def timed(f):
    def g(*a, **k):
        t = time.thread_time()  # this thread's CPU: pyarrow's writers encode on the calling thread
        try:
            return f(*a, **k)
        finally:
            with lock:
                enc[0] += time.thread_time() - t
    return g
pq.ParquetWriter.write_table = timed(pq.ParquetWriter.write_table)
pq.ParquetWriter.close = timed(pq.ParquetWriter.close)
if sys.argv[5] != "-":  # a first build: compiled kernels loaded and lazy imports done, not timed
    build_archive([sys.argv[5]], sys.argv[2] + "-warm", workers=int(sys.argv[4]))
r0 = resource.getrusage(resource.RUSAGE_SELF)
t0, c0 = time.perf_counter(), time.process_time()
m = build_archive([sys.argv[1]], sys.argv[2], workers=int(sys.argv[4]))
dt, cpu = time.perf_counter() - t0, time.process_time() - c0
r1 = resource.getrusage(resource.RUSAGE_SELF)
print(json.dumps({"seconds": dt, "cpu": cpu, "encode_cpu": enc[0], "words": m["totals"]["words_read"],
                  "samples": m["totals"]["samples"], "passes": len(m["passes"]), "reconciles": m["reconciles"],
                  "user": r1.ru_utime - r0.ru_utime, "sys": r1.ru_stime - r0.ru_stime,
                  "minor_faults": r1.ru_minflt - r0.ru_minflt, "peak_mb": r1.ru_maxrss / 1024}))
"""


def run_child(rec: Path, out: Path, workers: int, warm: Path | None = None) -> dict:
    """One build in a fresh process; with ``warm``, a build of those recordings first (not timed), so
    the figure leaves out what a process pays once (numba kernels loaded from the cache, imports)."""
    for p in (out, Path(f"{out}-warm")):
        if p.exists():
            shutil.rmtree(p)
    res = subprocess.run([sys.executable, "-c", CHILD, str(rec), str(out), str(ROOT), str(workers),
                          str(warm) if warm else "-"], capture_output=True, text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def run_floor(rec: Path) -> dict:
    res = subprocess.run([sys.executable, "-c", FLOOR, str(rec), str(ROOT)], capture_output=True, text=True,
                         check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def _best(runs: list[dict], key: str) -> dict:
    return min(runs, key=lambda r: r[key])


def bench_big(words: int, passes: int, workers: int, repeat: int = 1) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        rec = Path(tmp) / "rec"
        rec.mkdir()
        t0 = time.perf_counter()
        make(rec, words, passes)
        size = sum(os.path.getsize(p) for p in rec.iterdir())
        print(f"made {passes} recordings, {size / 1e6:.0f} MB, in {time.perf_counter() - t0:.1f} s")
        runs: dict[str, list[dict]] = {"n": [], "1": [], "floor": []}
        for _ in range(repeat):  # interleaved, so that the other work on the machine weighs on all alike
            runs["n"].append(run_child(rec, Path(tmp) / "archive", workers))
            arch = sum(p.stat().st_size for p in (Path(tmp) / "archive").rglob("*") if p.is_file())
            runs["1"].append(run_child(rec, Path(tmp) / "archive", 1))
            runs["floor"].append(run_floor(rec))
    n_w = runs["n"][0]["words"]
    wall = {k: _best(v, "seconds") for k, v in runs.items()}
    cpu = {k: _best(v, "cpu") for k, v in runs.items()}
    r = wall["n"]
    rate = {k: v["words"] / v["seconds"] for k, v in wall.items()}
    # CPU terms: the rate if the process had its cores to itself (workers cores; the floor and the
    # 1-worker build use one)
    rate_cpu = {"n": n_w / (cpu["n"]["cpu"] / min(workers, 2)), "1": n_w / cpu["1"]["cpu"],
                "floor": cpu["floor"]["words"] / cpu["floor"]["cpu"]}
    best = "" if repeat == 1 else f", best of {repeat}"
    print(f"decode + Parquet export of {n_w:,} words{best} (wall / CPU seconds):")
    labels = (("n", f"{workers} workers"), ("1", "1 worker"), ("floor", "floor: read + frombuffer + shift/mask"))
    for k, label in labels:
        print(f"  {label:40s} {wall[k]['seconds']:6.2f} s wall = {rate[k] / 1e6:6.2f} M words/s; "
              f"CPU {cpu[k]['cpu']:6.2f} s = {rate_cpu[k] / 1e6:6.2f} M words/s"
              f"{' at 2 cores busy' if k == 'n' else ' on one core'}")
    print(f"  {workers} workers: {rate['n'] / 1e6:.2f} M words/s wall, {rate_cpu['n'] / 1e6:.2f} in CPU terms "
          f"(target >= 8); {r['cpu'] / r['seconds']:.2f} cores busy; {workers} workers / 1 worker: "
          f"{rate['n'] / rate['1']:.2f}x wall, CPU {cpu['n']['cpu'] / cpu['1']['cpu']:.2f}x as much; archive / floor: "
          f"{rate['n'] / rate['floor']:.3f} wall, {rate_cpu['n'] / rate_cpu['floor']:.3f} in CPU terms")
    for k, label in (("n", f"{workers} workers"), ("1", "1 worker")):
        c = cpu[k]
        print(f"  Parquet encoding share, {label}: {c['encode_cpu']:.1f} s of {c['cpu']:.1f} s CPU = "
              f"{c['encode_cpu'] / c['cpu']:.0%} (the rest: reading, decoding, shaping the tables); "
              f"user {c['user']:.1f} s, system {c['sys']:.1f} s, {c['minor_faults']:,} minor page faults")
    print(f"  peak resident memory, {workers} workers: {max(x['peak_mb'] for x in runs['n']):.0f} MB (target < 1500); "
          f"1 worker: {max(x['peak_mb'] for x in runs['1']):.0f} MB")
    print(f"  archive {arch / 1e6:.0f} MB; manifest reconciles: {r['reconciles']}")


def bench_tiny(n: int, workers: int, repeat: int = 1) -> None:
    """Per-pass overhead: ``n`` tiny passes in one archive. Timed twice per repeat: in a process that
    built a 2-pass archive first (what each further pass costs: the figure the target is about), and
    in a fresh process (that plus what a process pays once: numba kernels loaded, lazy imports)."""
    with tempfile.TemporaryDirectory() as tmp:
        rec, warm = Path(tmp) / "rec", Path(tmp) / "rec-warm"
        rec.mkdir()
        warm.mkdir()
        make(rec, n * 640, n)  # 10 frames of 64 slots each
        make(warm, 2 * 640, 2)
        runs, cold = [], []
        for _ in range(repeat):
            runs.append(run_child(rec, Path(tmp) / "archive", workers, warm))
            cold.append(run_child(rec, Path(tmp) / "archive", workers))
        n_files = sum(1 for _ in (Path(tmp) / "archive").rglob("*.parquet"))
    r, c = _best(runs, "seconds"), _best(runs, "cpu")
    rc, cc = _best(cold, "seconds"), _best(cold, "cpu")
    k = r["passes"]
    best = "" if repeat == 1 else f" (best of {repeat})"
    print(f"per-pass overhead{best}: {k} tiny passes, {workers} workers, in {r['seconds']:.2f} s = "
          f"{r['seconds'] / k * 1e3:.1f} ms a pass wall, CPU {c['cpu'] / k * 1e3:.1f} ms a pass (target < 5); "
          f"{n_files / k:.1f} Parquet files a pass, their writers {c['encode_cpu'] / k * 1e3:.1f} ms CPU a pass "
          f"({c['encode_cpu'] / c['cpu']:.0%}); in a fresh process (kernels loaded inside the timing): "
          f"{rc['seconds']:.2f} s = {rc['seconds'] / k * 1e3:.1f} ms a pass wall, CPU {cc['cpu'] / k * 1e3:.1f} ms")


def bench_overlap(p: int) -> None:
    from lvdc.decoders.decode import overlapping_pairs

    spans = {k: (k * 10.0, k * 10.0 + 12.0) for k in range(p)}  # each pass overlaps the next
    t0 = time.perf_counter()
    pairs = overlapping_pairs(spans)
    t_sweep = time.perf_counter() - t0
    q = min(p, 2_000)  # the all-pairs loop find_duplicates had, on q passes, scaled by (p / q)^2
    t0 = time.perf_counter()
    brute = [(a, b) for a in range(q) for b in range(a + 1, q)
             if max(spans[a][0], spans[b][0]) <= min(spans[a][1], spans[b][1])]
    t_brute = (time.perf_counter() - t0) * (p / q) ** 2
    assert pairs[: len(brute)] == brute
    print(f"overlap detection, {p:,} passes ({len(pairs):,} overlapping pairs): sweep {t_sweep * 1e3:.1f} ms "
          f"(target < 1 s); the all-pairs loop it replaced: {t_brute:.1f} s (timed on {q:,}, scaled as P^2): "
          f"{t_brute / t_sweep:.0f}x")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--words", type=int, default=50_000_000)
    ap.add_argument("--passes", type=int, default=10)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--tiny", type=int, default=1000)
    ap.add_argument("--overlap", type=int, default=10_000)
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    if args.overlap:
        bench_overlap(args.overlap)
    if args.tiny:
        bench_tiny(args.tiny, args.workers, args.repeat)
    if args.words:
        bench_big(args.words, args.passes, args.workers, args.repeat)


if __name__ == "__main__":
    main()

"""Benchmark: decode + Parquet export of station recordings holding 50 million words (issue 7).

    python bench/bench_archive.py [--words 50000000] [--passes 10]

Writes ``--passes`` recordings (every slot filled with telemetry cycles: BTC, each periodic word
of the SA-203 dictionary, ETC; random data bits, except TASEC, which carries its own send time so
the clock survey is real), then runs ``build_archive``
in a child process and prints words per second end to end and the child's peak resident memory.
Targets (2-core machine): >= 5 M words/s, peak memory < 1.5 GB.
"""

from __future__ import annotations

import argparse
import json
import os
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


CHILD = r"""
import json, resource, sys, time
sys.path.insert(0, sys.argv[3])
from lvdc.archive.build import build_archive
t0 = time.perf_counter()
m = build_archive([sys.argv[1]], sys.argv[2])
dt = time.perf_counter() - t0
print(json.dumps({"seconds": dt, "words": m["totals"]["words_read"], "samples": m["totals"]["samples"],
                  "reconciles": m["reconciles"], "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--words", type=int, default=50_000_000)
    ap.add_argument("--passes", type=int, default=10)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        rec = Path(tmp) / "rec"
        rec.mkdir()
        t0 = time.perf_counter()
        make(rec, args.words, args.passes)
        size = sum(os.path.getsize(p) for p in rec.iterdir())
        print(f"made {args.passes} recordings, {size / 1e6:.0f} MB, in {time.perf_counter() - t0:.1f} s")
        out = subprocess.run([sys.executable, "-c", CHILD, str(rec), str(Path(tmp) / "archive"), str(ROOT)],
                             capture_output=True, text=True, check=True)
        r = json.loads(out.stdout.strip().splitlines()[-1])
        arch = sum(p.stat().st_size for p in (Path(tmp) / "archive").rglob("*") if p.is_file())
    rate = r["words"] / r["seconds"]
    print(f"decode + Parquet export: {r['words']:,} words in {r['seconds']:.2f} s = {rate / 1e6:.2f} M words/s "
          f"(target >= 5)")
    print(f"peak resident memory of the decoding process: {r['peak_mb']:.0f} MB (target < 1500)")
    print(f"archive {arch / 1e6:.0f} MB; manifest reconciles: {r['reconciles']}")


if __name__ == "__main__":
    main()

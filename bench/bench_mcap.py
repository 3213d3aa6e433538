"""Benchmark: MCAP export against the Parquet archive of the same input (issue 17).

    python bench/bench_mcap.py [--words 10000000] [--passes 10] [--repeat 1]

Writes the synthetic recordings of bench/bench_archive.py, builds the archive (decode + Parquet)
in one child process, then writes the MCAP from that archive in another, and prints both times,
the ratio MCAP / archive (target <= 1.0 on 10 M words) and the MCAP child's peak resident memory
(target < 1.5 GB on 50 M words). With ``--repeat N`` the archive and the MCAP are built N times,
alternating, and the median of the N ratios is printed too (on a shared machine one run's ratio
moves by ±25 %).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from bench_archive import make  # noqa: E402

# VmHWM: the child's own high water (ru_maxrss would carry the parent's over from the fork)
PEAK = r"""
import re, resource
def cpu_s():  # this process's CPU time, all threads: under contention it moves less than the wall clock
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime
def peak_mb():
    return int(re.search(r"VmHWM:\s*(\d+)", open("/proc/self/status").read()).group(1)) / 1024
"""

ARCHIVE = PEAK + r"""
import json, sys, time
sys.path.insert(0, sys.argv[3])
from lvdc.archive.build import build_archive
build_archive([sys.argv[1] + "-warm"], sys.argv[2] + "-warm")  # compiled kernels loaded, not timed
t0, c0 = time.perf_counter(), cpu_s()
m = build_archive([sys.argv[1]], sys.argv[2])
print(json.dumps({"seconds": time.perf_counter() - t0, "cpu_s": cpu_s() - c0, "words": m["totals"]["words_read"],
                  "samples": m["totals"]["samples"],
                  "peak_mb": peak_mb()}))
"""

MCAP = PEAK + r"""
import json, sys, time
sys.path.insert(0, sys.argv[3])
from lvdc.archive.mcap_export import write_mcap
write_mcap(sys.argv[1] + "-warm", sys.argv[2] + ".warm")  # compiled kernels loaded, not timed
t0, c0 = time.perf_counter(), cpu_s()
s = write_mcap(sys.argv[1], sys.argv[2])
print(json.dumps({"seconds": time.perf_counter() - t0, "cpu_s": cpu_s() - c0, "messages": s["messages"],
                  "peak_mb": peak_mb()}))
"""


def _child(code: str, *args: str) -> dict:
    out = subprocess.run([sys.executable, "-c", code, *args, str(ROOT)], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--words", type=int, default=10_000_000)
    ap.add_argument("--passes", type=int, default=10)
    ap.add_argument("--repeat", type=int, default=1, help="build both N times, alternating; print the medians")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        rec = Path(tmp) / "rec"
        rec.mkdir()
        t0 = time.perf_counter()
        make(rec, args.words, args.passes)
        (Path(tmp) / "rec-warm").mkdir()
        make(Path(tmp) / "rec-warm", 64_000, 2)
        print(f"made {args.passes} recordings of {args.words:,} words in {time.perf_counter() - t0:.1f} s")
        runs = []
        for k in range(max(args.repeat, 1)):
            arch = Path(tmp) / f"archive{k}"
            a = _child(ARCHIVE, str(rec), str(arch))
            # a new file each run, as each archive is a new folder: replacing the last run's file
            # would add the unlink of ~600 MB (0.3 s here) to the MCAP's time only
            out = Path(tmp) / f"out{k}.mcap"
            m = _child(MCAP, str(arch), str(out))
            runs.append((a, m))
            size = os.path.getsize(out)
            if k:  # disk: one archive is enough
                shutil.rmtree(arch)
                shutil.rmtree(str(arch) + "-warm", ignore_errors=True)
                os.unlink(out)
    print(f"archive (decode + Parquet): {a['words']:,} words, {a['samples']:,} samples in {a['seconds']:.2f} s, "
          f"peak {a['peak_mb']:.0f} MB")
    print(f"MCAP: {m['messages']:,} messages in {m['seconds']:.2f} s = {m['messages'] / m['seconds'] / 1e6:.2f} M/s, "
          f"{size / 1e6:.0f} MB ({size / max(m['messages'], 1):.1f} B/message), peak {m['peak_mb']:.0f} MB "
          "(target < 1500 on 50 M words)")
    print(f"ratio MCAP / archive: {m['seconds'] / a['seconds']:.2f} (target <= 1.0); CPU time (all threads): "
          f"MCAP {m['cpu_s']:.1f} s, archive {a['cpu_s']:.1f} s, ratio {m['cpu_s'] / a['cpu_s']:.2f}")
    if len(runs) > 1:
        wall = [m["seconds"] / a["seconds"] for a, m in runs]
        cpu = [m["cpu_s"] / a["cpu_s"] for a, m in runs]
        print(f"{len(runs)} runs: wall ratios {', '.join(f'{r:.2f}' for r in wall)}, "
              f"median {statistics.median(wall):.2f}; "
              f"CPU ratios {', '.join(f'{r:.2f}' for r in cpu)}, median {statistics.median(cpu):.2f}")


if __name__ == "__main__":
    main()

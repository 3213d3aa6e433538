"""Benchmark: the cost of damaged input is bounded (issue 12, finding 3; docs/dev/trust.md section 2).

    python bench/bench_trust.py [--bytes 1e9] [--archive-bytes 1e8] [--frames 400000] [--keep]

Builds, in a temporary directory (check ``df -h /tmp``; it needs about twice ``--bytes``):

* a clean recording of about ``--bytes`` bytes (every slot a random SA-203 word), and the same with
  **every frame damaged** (one bit flipped in slot 0: CRC and that word's parity fail), then measures,
  each in a fresh subprocess, the peak RSS of ``lvdc info`` (``summarize_recording``) and of the
  decoder iteration (``survey`` + ``emit_pass``, consuming the batches) and of ``lvdc decode`` as
  users run it (``build_archive``: samples, received, quarantine, wide tables, events, issues
  written), and prints the ratio damaged / clean (target: within 1.5x);
* ``--frames`` frames in order and the same frames with every pair swapped (each pair: one missing
  row, then one out_of_order row), and prints the read time of both and their ratio (the reader's
  accounting is O(n log n); it was quadratic: 400 k frames took 60 s).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from lvdc.telemetry.dictionary import default_dictionary  # noqa: E402
from lvdc.telemetry.recording import RecordingHeader, pack_frames  # noqa: E402
from lvdc.telemetry.words import pack_telemetry_words  # noqa: E402

SLOTS = 64


def make(path: Path, n_bytes: int, *, damaged: bool = False, swapped: bool = False, seed: int = 0) -> int:
    """Write a recording of about ``n_bytes`` in steps (bounded memory); returns its frame count."""
    d = default_dictionary()
    h = RecordingHeader(station="BDA", acquisition_ns=0, dictionary_name=d.name, dictionary_sha256=d.sha256,
                        slots_per_frame=SLOTS, metadata={"mission": "bench"})
    fb = h.frame_bytes
    n_frames = max(2, n_bytes // fb) & ~1
    rng = np.random.default_rng(seed)
    step = 20_000
    with open(path, "wb") as f:
        f.write(h.pack())
        for f0 in range(0, n_frames, step):
            nf = min(step, n_frames - f0)
            words = pack_telemetry_words(rng.choice(d.codes, nf * SLOTS),
                                         rng.integers(0, 2**26, nf * SLOTS).astype(np.uint32)).reshape(nf, SLOTS)
            counter = np.arange(f0, f0 + nf, dtype=np.int64)
            if swapped:
                counter = counter.reshape(-1, 2)[:, ::-1].ravel()
            data = pack_frames(h, counter.astype(np.uint32), counter * h.frame_period_ns, words)
            if damaged:
                a = np.frombuffer(data, np.uint8).reshape(nf, fb).copy()
                a[:, 20] ^= 0x01  # inside slot 0 (bytes 16..20): the frame's CRC and the word's parity fail
                data = a.tobytes()
            f.write(data)
    return n_frames


CHILD = r"""
import resource, sys, time
sys.path.insert(0, sys.argv[1])
what, path = sys.argv[2], sys.argv[3]
from pathlib import Path
from lvdc.decoders.decode import emit_pass, find_duplicates, survey
from lvdc.decoders.station import summarize_recording
from lvdc.telemetry.recording import RecordingReader
t0 = time.perf_counter()
if what == "info":
    s = summarize_recording(path)
    n = s["words"]["samples"] + s["words"]["quarantined"]
elif what == "archive":  # lvdc decode as users run it: every table written
    import tempfile
    from lvdc.archive.build import build_archive
    with tempfile.TemporaryDirectory(dir=Path(path).parent) as out:
        m = build_archive([path], Path(out) / "archive")
    n = m["totals"]["words_read"]
elif what == "decode":
    infos, d, grr = survey([Path(path)], None, workers=1)
    drop, kept = find_duplicates(infos, d, grr)
    n = 0
    for b in emit_pass(infos[0], d, grr, drop, kept):
        n += len(b) + len(b.quarantine) + len(b.issues)
else:
    n = 0
    with RecordingReader(path, keep_issues=False) as r:
        for b in r:
            n += len(b)
dt = time.perf_counter() - t0
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, dt, n)
"""


def measure(what: str, path: Path) -> tuple[float, float]:
    """(peak RSS in MB, seconds) of one fresh subprocess doing ``what`` on ``path``."""
    out = subprocess.run([sys.executable, "-c", CHILD, str(ROOT), what, str(path)], check=True,
                         capture_output=True, text=True).stdout.split()
    return int(out[0]) / 1024, float(out[1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bytes", type=float, default=1e9, help="size of each memory-test recording (default 1 GB)")
    ap.add_argument("--archive-bytes", type=float, default=1e8,
                    help="size of the recordings decoded into a whole archive (default 100 MB)")
    ap.add_argument("--frames", type=int, default=400_000, help="frames of the out-of-order test")
    ap.add_argument("--keep", action="store_true", help="keep the temporary directory")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-trust-"))
    free = shutil.disk_usage(tmp).free
    if free < 2.2 * args.bytes + 400e6:
        sys.exit(f"not enough space in {tmp}: {free / 1e9:.1f} GB free, need {2.2 * args.bytes / 1e9:.1f} GB; "
                 "use a smaller --bytes")
    try:
        clean, damaged = tmp / "clean.lvdc", tmp / "damaged.lvdc"
        n = make(clean, int(args.bytes))
        make(damaged, int(args.bytes), damaged=True)
        print(f"memory: {clean.stat().st_size / 1e6:.0f} MB recordings, {n} frames, every frame damaged in the second")
        for what in ("info", "decode"):
            rc, tc = measure(what, clean)
            rd, td = measure(what, damaged)
            print(f"  {what:7s} peak RSS clean {rc:7.0f} MB ({tc:5.1f} s), damaged {rd:7.0f} MB ({td:5.1f} s): "
                  f"ratio {rd / rc:.2f} (target <= 1.5)")
        clean.unlink()
        damaged.unlink()
        # the whole archive is slower (every table written): measured on --archive-bytes
        make(clean, int(args.archive_bytes))
        make(damaged, int(args.archive_bytes), damaged=True)
        rc, tc = measure("archive", clean)
        rd, td = measure("archive", damaged)
        print(f"  archive ({args.archive_bytes / 1e6:.0f} MB) peak RSS clean {rc:7.0f} MB ({tc:5.1f} s), damaged "
              f"{rd:7.0f} MB ({td:5.1f} s): ratio {rd / rc:.2f} (target <= 1.5)")
        clean.unlink()
        damaged.unlink()
        fb = 20 + 5 * SLOTS
        inorder, swapped = tmp / "inorder.lvdc", tmp / "swapped.lvdc"
        make(inorder, args.frames * fb)
        make(swapped, args.frames * fb, swapped=True)
        _, ti = measure("read", inorder)
        _, ts = measure("read", swapped)
        print(f"out of order: {args.frames} frames read in order {ti:.2f} s, every pair swapped {ts:.2f} s: "
              f"ratio {ts / ti:.1f}")
        quarter = tmp / "swapped-quarter.lvdc"
        make(quarter, args.frames // 4 * fb, swapped=True)
        _, tq = measure("read", quarter)
        print(f"  scaling: {args.frames // 4} swapped frames {tq:.2f} s; 4x the frames cost {ts / tq:.1f}x "
              "(O(n log n): about 4; quadratic: 16)")
    finally:
        if args.keep:
            print(f"kept {tmp}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()

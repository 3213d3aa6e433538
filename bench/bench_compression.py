"""Benchmark of the compression codecs: throughput on one core, and the ratios at K = 4 LSB.

    .venv/bin/python bench/bench_compression.py            # synthetic fixture run (tests/)
    .venv/bin/python bench/bench_compression.py RUN_DIR    # a simulator run directory

Prints, not asserts (DESIGN.md: bench/ holds benchmarks that print). The issue's throughput target
is ZOP and FOP encoding >= 5 million samples/s on one core.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from lvdc.compression import (  # noqa: E402
    CODECS,
    best_coding,
    dpcm_encode,
    dpcm_reconstruct,
    encode,
    pack_block,
    reconstruct,
    unpack_block,
)
from lvdc.studies.compression_ratios import analyze_run  # noqa: E402

N_SAMPLES = 5_000_000
APERTURE_LSB = 4


def _best_of(fn, repeat: int = 3) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def throughput() -> None:
    rng = np.random.default_rng(1966)
    # a gimbal-like signal: slow sinusoid + random walk + noise, in LSB
    t = np.arange(N_SAMPLES)
    x = np.round(30000 * np.sin(t / 15000.0) + np.cumsum(rng.normal(0, 0.3, N_SAMPLES)) + rng.normal(0, 2, N_SAMPLES))
    x = x.astype(np.int64)
    print(f"throughput, {N_SAMPLES:,} samples, K = {APERTURE_LSB} LSB, one core (best of 3)")
    print(f"{'codec':6} {'encode Msample/s':>17} {'decode Msample/s':>17} {'sent':>10}")
    for codec in CODECS:
        encode(x[:100], APERTURE_LSB, codec)  # compile / load cache
        c = encode(x, APERTURE_LSB, codec)
        te = _best_of(lambda: encode(x, APERTURE_LSB, codec))
        td = _best_of(lambda: reconstruct(c))
        print(f"{codec:6} {N_SAMPLES / te / 1e6:17.1f} {N_SAMPLES / td / 1e6:17.1f} {c.n_sent:10,}")
    # the word layout on ZOP's tuples: choosing the coding (every unit, predictor, width and table
    # threshold), packing, and reading back
    c = encode(x, APERTURE_LSB, "zop")
    pack_block(encode(x[:1000], APERTURE_LSB, "zop"), 0o0044)  # compile / load cache
    tc = _best_of(lambda: best_coding(c.index, c.value_lsb), 1)
    coding = best_coding(c.index, c.value_lsb)
    tp = _best_of(lambda: pack_block(c, 0o0044, coding), 1)
    words = pack_block(c, 0o0044, coding)
    tu = _best_of(lambda: unpack_block(words), 1)
    print(f"layout {c.n_sent:,} ZOP tuples -> {len(words):,} words ({26 * len(words) / N_SAMPLES:.2f} bits/sample, "
          f"{coding}): choose {c.n_sent / tc / 1e6:.2f}, pack {c.n_sent / tp / 1e6:.2f}, "
          f"unpack {c.n_sent / tu / 1e6:.1f} M tuples/s")
    m = 1_000_000
    dpcm_reconstruct(dpcm_encode(x[:100], APERTURE_LSB))  # compile / load cache, both ends
    te = _best_of(lambda: dpcm_encode(x[:m], APERTURE_LSB), 1)
    c = dpcm_encode(x[:m], APERTURE_LSB)
    td = _best_of(lambda: dpcm_reconstruct(c), 1)
    print(f"{'dpcm':6} {m / te / 1e6:17.1f} {m / td / 1e6:17.1f}   1 M samples; predictor and aperture by trial")


def ratios(run_dir: Path) -> None:
    rep = analyze_run(run_dir, apertures_lsb=(APERTURE_LSB,))
    print(f"\nbits per sample at K = {APERTURE_LSB} LSB on {run_dir} ({rep.duration_s:.0f} s; "
          f"26-bit raw words = 26; sz3 {'installed' if rep.sz3_available else 'NOT installed'})")
    print("classic: best of zop/zoi/fop/foi in LVDC words; ideal: the best classic codec's tuples under an "
          "ideal zero-order code (a lower bound for any per-tuple layout of them)")
    print(f"{'qty':6} {'best':4} {'classic':>8} {'ideal':>7} {'dpcm':>7} {'sz3':>7} {'fl_d1':>7} {'floor':>7} "
          f"{'cls/d1':>7} {'idl/d1':>7} {'cls/fl':>7} {'idl/fl':>7} {'dpcm/d1':>7} {'dpcm/fl':>7} {'dp/sz3':>6} "
          f"{'zstd':>7} {'pq-dbp':>7} {'pq-bss':>7}")
    lossless = {b.quantity: b for b in rep.lossless}

    def r(v: float) -> str:
        return f"{v:.2f}" if np.isfinite(v) else "-"

    for s in rep.summary(APERTURE_LSB):
        b = lossless[s["quantity"]]
        print(f"{s['quantity']:6} {s['best_classic']:4} {s['best_classic_bits']:8.3f} {s['classic_ideal_bits']:7.3f} "
              f"{s['dpcm_bits']:7.3f} {s['sz3_bits']:7.3f} {s['floor_d1_bits']:7.3f} {s['floor_bits']:7.3f} "
              f"{r(s['classic_over_floor_d1']):>7} {r(s['classic_ideal_over_floor_d1']):>7} "
              f"{r(s['classic_over_floor']):>7} {r(s['classic_ideal_over_floor']):>7} "
              f"{r(s['dpcm_over_floor_d1']):>7} {r(s['dpcm_over_floor']):>7} "
              f"{r(s['dpcm_over_sz3']):>6} {b.zstd_raw_bits:7.3f} {b.parquet_delta_binary_packed_bits:7.3f} "
              f"{b.parquet_byte_stream_split_bits:7.3f}")
    print("\nall quantities together vs the budget "
          f"({rep.budget_words:.0f} words = 200/min x {rep.duration_s:.0f} s x (1 - coverage {rep.coverage}))")
    for t in rep.totals:
        print(f"  {t['method']:5} {t['n_words']:8d} words  {t['words_per_min']:8.1f} words/min  "
              f"fits={t['fits_budget']}  within bound={t['all_within_bound']}")


def main() -> None:
    throughput()
    if len(sys.argv) > 1:
        ratios(Path(sys.argv[1]))
        return
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
    from compression_fixtures import write_run

    with tempfile.TemporaryDirectory() as tmp:
        ratios(write_run(Path(tmp) / "run", duration_s=2000.0))


if __name__ == "__main__":
    main()

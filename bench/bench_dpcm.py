"""Benchmark of the modern codec (dpcm): encode samples/s, bytes per block against the whole search, SZ3.

    .venv/bin/python bench/bench_dpcm.py [--baseline main] [--repeat 3] [--profile] [--scan N [--seed S]]

Issue 17's target: dpcm encodes at least 5 M samples/s on one core, at the bits per sample it
had before (within 1 %), still no worse than SZ3 (``pysz``, the ``baselines`` extra) at the same
absolute bound. Inputs: the gimbal-like synthetic signal of ``bench_compression.py`` (1 M
samples) and the section III.M quantities of the synthetic run of the compression tests
(``tests/compression_fixtures.py``, 2,000 s and 8,000 s: blocks of 2,000 to 80,300 samples, the
sizes the downlink and the compression-ratio study code), each quantity one block.

Every block is coded, in the same process on the same samples, by

* ``new``: this checkout's default search;
* ``base``: the default search of ``--baseline`` (a git ref, default ``main``): its
  ``lvdc/compression/modern.py`` is read with ``git show`` and imported beside this one, so the
  speed ratio is measured in the same run (the cores are shared; contention cancels);
* ``whole``: ``search="whole"``, every trial coding the whole block (the exhaustive search the
  estimate-ranked one must match within 1 % per block);
* SZ3 at the same bound.

Times are CPU seconds of this thread (``time.thread_time``), best of ``--repeat``: other
processes on the cores lengthen the wall time, much less the CPU time. ``--profile`` splits the
new search's CPU time into estimates, trial codings and the rest (Python). ``--scan N`` codes N
random blocks instead (families of signals the fixture does not hold: wrapped ramps, phases,
accelerating navigation words, sparse steps, staircases, pulses; 2,000 to 30,000 samples, K of
1, 4 or 30; ``tests/compression_fixtures.py``'s ``scan_blocks``, seeded by ``--seed``) with the three
searches and prints each block's bytes against the whole search.
Prints, not asserts (DESIGN.md); tests/test_compression_modern.py asserts the per-block bytes.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.util
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # this checkout's lvdc, not an installed one

import numpy as np  # noqa: E402

from lvdc.compression import modern  # noqa: E402
from lvdc.compression import dpcm_encode, dpcm_reconstruct  # noqa: E402
from lvdc.simulator.compression_buffer import III_M_QUANTITIES  # noqa: E402
from lvdc.studies.baselines import sz3_roundtrip  # noqa: E402
from lvdc.telemetry.dictionary import default_dictionary  # noqa: E402

APERTURE_LSB = 4
TARGET_SAMPLES_PER_S = 5e6  # issue 17
N_SYNTHETIC = 1_000_000
MAX_BYTES_OVER_WHOLE = 0.01  # issue 17: within 1 % of the whole search, per block


def _synthetic() -> np.ndarray:
    rng = np.random.default_rng(1966)
    t = np.arange(N_SYNTHETIC)
    x = 30000 * np.sin(t / 15000.0) + np.cumsum(rng.normal(0, 0.3, N_SYNTHETIC)) + rng.normal(0, 2, N_SYNTHETIC)
    return np.round(x).astype(np.int64)


def _fixture_series(duration_s: float) -> dict[str, np.ndarray]:
    sys.path.insert(0, str(ROOT / "tests"))
    from compression_fixtures import make_truth

    truth = make_truth(duration_s)
    d = default_dictionary()
    out = {}
    for name in III_M_QUANTITIES:
        if name not in truth.columns or name not in d:
            continue
        v = truth[name].to_numpy()
        v = v[np.isfinite(v)]
        bits, _ = d[name].encode(v, saturate=True)
        raw = bits.astype(np.int64)
        out[name] = raw - ((raw >> 25) << 26)  # the signed 26-bit word
    return out


def _baseline_encoder(ref: str):
    """``dpcm_encode`` of ``ref``'s modern.py, imported from a copy (None when git cannot show it)."""
    try:
        src = subprocess.run(
            ["git", "-C", str(ROOT), "show", f"{ref}:lvdc/compression/modern.py"],
            check=True, capture_output=True, text=True,
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    digest = hashlib.sha1(src.encode()).hexdigest()[:12]
    # a stable directory per source, so numba's cache of the copy survives between runs
    where = Path(tempfile.gettempdir()) / "lvdc-bench-dpcm" / digest
    where.mkdir(parents=True, exist_ok=True)
    path = where / f"dpcm_baseline_{digest}.py"
    if not path.exists():
        path.write_text(src)
    spec = importlib.util.spec_from_file_location(path.stem, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[path.stem] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod.dpcm_encode


def _cpu(fn, repeat: int):
    best = None
    for _ in range(repeat):
        t0 = time.thread_time()
        out = fn()
        dt = time.thread_time() - t0
        best = dt if best is None else min(best, dt)
    return out, best


class _Profile:
    """CPU time of the new search's estimate and trial calls (``--profile``)."""

    def __init__(self) -> None:
        self.est = self.code = 0.0
        self.n_est = self.n_code = 0
        self._restore = (modern._Trials.code, modern._Trials.estimates)
        modern._Trials.code = self._timed(modern._Trials.code, "code")
        modern._Trials.estimates = self._timed(modern._Trials.estimates, "est")

    def _timed(self, method, key: str):
        """``method`` (of modern._Trials) adding its thread CPU time to ``self.<key>`` and a call to
        ``self.n_<key>``."""
        prof = self

        def timed(trials, *args, **kwargs):
            t0 = time.thread_time()
            r = method(trials, *args, **kwargs)
            setattr(prof, key, getattr(prof, key) + time.thread_time() - t0)
            setattr(prof, f"n_{key}", getattr(prof, f"n_{key}") + 1)
            return r

        return timed

    def close(self) -> None:
        modern._Trials.code, modern._Trials.estimates = self._restore


def _row(name, x, base_encode, repeat, totals):
    c, t_new = _cpu(lambda: dpcm_encode(x, APERTURE_LSB), repeat)
    err = float(np.max(np.abs(dpcm_reconstruct(c) - x))) if x.size else 0.0
    whole = dpcm_encode(x, APERTURE_LSB, search="whole")
    if base_encode is not None:
        cb, t_base = _cpu(lambda: base_encode(x, APERTURE_LSB), repeat)
        nb_base = len(cb.payload)
    else:
        t_base, nb_base = float("nan"), -1
    sz = sz3_roundtrip(x, APERTURE_LSB)
    sz_bits = sz[0] if sz is not None else float("nan")
    nb, nb_whole = len(c.payload), len(whole.payload)
    over = nb / nb_whole - 1
    flag = " <-- over 1 %" if over > MAX_BYTES_OVER_WHOLE else ""
    bits = 8.0 * nb / x.size
    print(f"{name:10} {x.size:>9,} {x.size / t_new / 1e6:8.2f} {x.size / t_base / 1e6:8.2f} {t_base / t_new:7.2f} "
          f"{nb:>7} {nb_whole:>7} {100 * over:+7.2f} {nb_base:>7} {bits:8.3f} {sz_bits:8.3f} {bits / sz_bits:7.3f} "
          f"{err:5.0f} {x.size / t_new / TARGET_SAMPLES_PER_S:7.3f}{flag}")
    for key, v in (("n", x.size), ("new", t_new), ("base", t_base), ("bytes", nb), ("whole", nb_whole),
                   ("sz", sz_bits * x.size / 8.0)):
        totals[key] = totals.get(key, 0.0) + v
    totals["over"] = max(totals.get("over", -1.0), over)
    totals["n_over"] = totals.get("n_over", 0) + (over > MAX_BYTES_OVER_WHOLE)
    totals["worse_than_sz3"] = totals.get("worse_than_sz3", 0) + (bits > sz_bits)


def _total(label, t):
    n = t["n"]
    print(f"{label:10} {int(n):>9,} {n / t['new'] / 1e6:8.2f} {n / t['base'] / 1e6:8.2f} {t['base'] / t['new']:7.2f} "
          f"{int(t['bytes']):>7} {int(t['whole']):>7} {100 * (t['bytes'] / t['whole'] - 1):+7.2f} {'':>7} "
          f"{8 * t['bytes'] / n:8.3f} {8 * t['sz'] / n:8.3f} {t['bytes'] / t['sz']:7.3f} {'':>5} "
          f"{n / t['new'] / TARGET_SAMPLES_PER_S:7.3f}")
    print(f"{'':10} worst block {100 * t['over']:+.2f} % over the whole search, {int(t['n_over'])} block(s) over 1 %, "
          f"{int(t['worse_than_sz3'])} worse than SZ3")


def _scan(count: int, base_encode, seed: int = 17) -> None:
    sys.path.insert(0, str(ROOT / "tests"))
    from compression_fixtures import scan_blocks

    print(f"{'block':8} {'samples':>7} {'K':>3} {'new B':>7} {'base B':>7} {'whole B':>7} {'new %':>8} {'base %':>8}")
    over = {"new": 0, "base": 0}
    worst = {"new": -1.0, "base": -1.0}
    for _, kind, n, k, x in scan_blocks(seed, count):
        nb = {"new": len(dpcm_encode(x, k).payload), "whole": len(dpcm_encode(x, k, search="whole").payload)}
        nb["base"] = len(base_encode(x, k).payload) if base_encode is not None else -1
        rel = {key: nb[key] / nb["whole"] - 1 for key in ("new", "base")}
        for key in over:
            over[key] += rel[key] > MAX_BYTES_OVER_WHOLE
            worst[key] = max(worst[key], rel[key])
        print(f"{kind:8} {n:>7,} {k:>3} {nb['new']:>7} {nb['base']:>7} {nb['whole']:>7} {100 * rel['new']:+8.2f} "
              f"{100 * rel['base']:+8.2f}")
    print(f"{count} random blocks (seed {seed}): over 1 % of the whole search: new {over['new']}, base {over['base']}; "
          f"worst new {100 * worst['new']:+.2f} %, base {100 * worst['base']:+.2f} %")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default="main", help="git ref whose dpcm search is timed beside this one")
    ap.add_argument("--repeat", type=int, default=3, help="codings per block and search; the fastest counts")
    ap.add_argument("--profile", action="store_true", help="split the new search's time (estimates, trials, rest)")
    ap.add_argument("--scan", type=int, default=0, metavar="N", help="bytes of N random blocks against the whole search")
    ap.add_argument("--seed", type=int, default=17, help="seed of the --scan blocks")
    args = ap.parse_args()
    base_encode = _baseline_encoder(args.baseline)
    if args.scan:
        _scan(args.scan, base_encode, args.seed)
        return
    warm = np.arange(100, dtype=np.int64)
    dpcm_reconstruct(dpcm_encode(warm, APERTURE_LSB))  # compile / load the caches
    if base_encode is not None:
        base_encode(warm, APERTURE_LSB)
    print(f"dpcm at K = {APERTURE_LSB} LSB, one core, CPU time of this thread, best of {args.repeat}. "
          f"new: this checkout; base: {args.baseline if base_encode else '(unavailable)'}; whole: search='whole' "
          "(every trial codes the whole block). Ms/s: M samples per CPU second; speed: base time / new time; "
          "bytes: payload; over: new over whole, %; b/s: new payload bits per sample (SZ3: its whole buffer); "
          "|err|: max error of new after decoding, LSB; /5M: new over issue 17's 5 M samples/s.")
    print(f"{'input':10} {'samples':>9} {'new Ms/s':>8} {'base':>8} {'speed':>7} {'new B':>7} {'whole B':>7} "
          f"{'over %':>7} {'base B':>7} {'new b/s':>8} {'sz3 b/s':>8} {'dp/sz3':>7} {'|err|':>5} {'/5M':>7}")
    _row("synthetic", _synthetic(), base_encode, args.repeat, {})
    short: dict = {}
    for duration_s in (2000.0, 8000.0):
        totals: dict = {}
        for name, x in _fixture_series(duration_s).items():
            _row(f"{name}@{duration_s:.0f}", x, base_encode, args.repeat, totals)
        _total("fixture", totals)
        print(f"{'':10} (all III.M quantities of the {duration_s:.0f} s run)")
        for key in ("n", "new", "base", "bytes", "whole", "sz"):
            short[key] = short.get(key, 0.0) + totals[key]
        short["over"] = max(short.get("over", -1.0), totals["over"])
        short["n_over"] = short.get("n_over", 0) + totals["n_over"]
        short["worse_than_sz3"] = short.get("worse_than_sz3", 0) + totals["worse_than_sz3"]
    _total("both runs", short)
    print(f"{'':10} (the fixture blocks of both runs: 2,000 to 80,300 samples)")
    if args.profile:
        # the profile's own run: every fixture block coded once more, with the hooks on
        prof = _Profile()
        n = 0
        t_prof = 0.0
        for duration_s in (2000.0, 8000.0):
            for x in _fixture_series(duration_s).values():
                t0 = time.thread_time()
                dpcm_encode(x, APERTURE_LSB)
                t_prof += time.thread_time() - t0
                n += x.size
        prof.close()
        rest = t_prof - prof.est - prof.code
        print(f"profile of new on the fixture blocks ({n:,} samples, {1e3 * t_prof:.0f} ms CPU, hooks included): "
              f"estimates {100 * prof.est / t_prof:.0f} % ({prof.n_est} calls), trial codings "
              f"{100 * prof.code / t_prof:.0f} % ({prof.n_code} calls), the rest (Python, apertures, "
              f"packing) {100 * rest / t_prof:.0f} %")


if __name__ == "__main__":
    main()

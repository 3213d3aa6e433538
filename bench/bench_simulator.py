"""Benchmark of the SA-203 simulator: prints real-time factors (simulated s per wall-clock s).

Targets (issue 3): >= 300x for powered flight (GRR to S-IVB cutoff, 25 Hz minor loop) and
>= 3,000x for the four-orbit mission. The first call compiles the numba kernels (cached on disk
afterwards); it is a warm-up and not timed. Run: ``.venv/bin/python bench/bench_simulator.py``.

Issue 17: ``lvdc simulate`` end to end (flight, downlink plan, recordings, tables:
:func:`lvdc.simulator.pipeline.run_mission`) linear in mission time, 12 orbits at most 3.3x the
wall time of 4 (the ratio is printed; both runs in the same process, so contention mostly cancels).
``--end-to-end-only`` skips the flight-only figures.

Issue 17 (``lvdc demo`` warm under 6 s): the downlink plan of the four-orbit run (the slot
scheduler and the compression buffer) against the flight that produced it, CPU time, best of 3 in
the same process; ``--downlink-only`` prints only that line. Measured one after the other with the
test suite running on the other core: before this branch's changes (04bae60) the plan took 1.75 s
CPU, 1.34x the flight's 1.31 s; after, 0.92 s, 1.16x the flight's 0.79 s (the flight got faster too).

``--demo BASELINE [--rounds N]``: ``lvdc demo --out D --json`` as a user runs it (a fresh process,
``python -m lvdc.cli`` from this checkout's root), alternated with the same from the checkout
``BASELINE`` (another worktree of the repository) so that contention on a shared machine falls on
both; prints each run's wall and CPU (user + system, from the child's rusage) and the best and
median of each, and their ratios. One untimed run of each first (numba's cache). Branch demo2,
against main 2fa4e4b, five rounds at load about 2: best 4.39 / 5.08 s, median 4.47 / 6.37 s, CPU
median 4.36 / 6.12 s (docs/dev/status.md, section ``demo2``).
"""

from __future__ import annotations

import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from lvdc.simulator.pipeline import run_mission
from lvdc.simulator.run import simulate
from lvdc.simulator.scenario import default_scenario

POWERED_TARGET = 300.0
MISSION_TARGET = 3000.0
LINEAR_RATIO_TARGET = 3.3  # issue 17: 12 orbits / 4 orbits, end to end


def _best_of(n: int, orbits: float):
    best = float("inf")
    result = None
    for _ in range(n):
        t0 = time.perf_counter()
        result = simulate(default_scenario(), orbits=orbits)
        best = min(best, time.perf_counter() - t0)
    return best, result


def end_to_end() -> None:
    walls = {}
    with tempfile.TemporaryDirectory() as tmp:
        run_mission(f"{tmp}/warm", orbits=0.05)  # warm-up: numba compilation / cache load
        for orbits in (1, 4, 12):
            t0 = time.perf_counter()
            s = run_mission(f"{tmp}/o{orbits}", orbits=orbits)
            walls[orbits] = time.perf_counter() - t0
            print(f"lvdc simulate --orbits {orbits:2d}: {walls[orbits]:6.2f} s wall, "
                  f"{s['telemetry']['words_sent']:,} words sent, {s['telemetry']['compression_intervals']} "
                  "compression intervals")
    print(f"end to end, 12 orbits / 4 orbits: {walls[12] / walls[4]:.2f}x wall "
          f"(target <= {LINEAR_RATIO_TARGET}x; the mission-time ratio is about 2.9x)")


def downlink_share() -> None:
    from lvdc.simulator.downlink import plan_downlink
    from lvdc.simulator.pipeline import downlink_config

    sc = default_scenario()
    simulate(sc, orbits=0.05)  # warm-up: numba compilation / cache load
    fly = plan = float("inf")
    for _ in range(3):
        t0 = time.process_time()
        res = simulate(sc, orbits=4)
        fly = min(fly, time.process_time() - t0)
    truth = res.table.to_pandas()
    requests = res.telemetry_requests.to_pandas()
    cfg = downlink_config(sc)
    for _ in range(3):
        t0 = time.process_time()
        dl = plan_downlink(requests, truth, config=cfg, passes=res.passes)
        plan = min(plan, time.process_time() - t0)
    print(f"downlink plan, 4 orbits: {plan:.3f} s CPU for {len(dl.sent):,} words sent, against the flight's "
          f"{fly:.3f} s: {plan / fly:.2f}x")


def _demo_once(checkout: Path, out: Path) -> tuple[float, float]:
    """One ``lvdc demo`` from ``checkout`` (its ``lvdc/`` first on the path): (wall s, CPU s)."""
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "lvdc.cli", "demo", "--out", str(out), "--json"],
                            cwd=checkout, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode not in (0, 3):
        raise SystemExit(f"lvdc demo from {checkout} failed (exit {proc.returncode})")
    return wall, usage.ru_utime + usage.ru_stime


def demo_against(baseline: Path, rounds: int) -> None:
    here = Path(__file__).resolve().parents[1]
    runs: dict[str, list[tuple[float, float]]] = {"this": [], "baseline": []}
    trees = {"this": here, "baseline": baseline.resolve()}
    with tempfile.TemporaryDirectory() as tmp:
        for name, tree in trees.items():  # warm-up: each checkout's numba cache
            _demo_once(tree, Path(tmp) / name)
        for i in range(rounds):
            for name, tree in trees.items():
                wall, cpu = _demo_once(tree, Path(tmp) / name)
                runs[name].append((wall, cpu))
                print(f"round {i + 1} {name:8s} ({tree}): {wall:5.2f} s wall, {cpu:5.2f} s CPU, "
                      f"load {os.getloadavg()[0]:.1f}")
    stats = {}
    for name, r in runs.items():
        walls, cpus = [w for w, _ in r], [c for _, c in r]
        stats[name] = (min(walls), statistics.median(walls), statistics.median(cpus))
        print(f"{name:8s}: wall best {stats[name][0]:.2f} s, median {stats[name][1]:.2f} s; "
              f"CPU median {stats[name][2]:.2f} s")
    t, b = stats["this"], stats["baseline"]
    print(f"this / baseline: wall best {t[0] / b[0]:.2f}x, wall median {t[1] / b[1]:.2f}x, "
          f"CPU median {t[2] / b[2]:.2f}x (target: warm under 6 s)")


def main() -> None:
    if "--demo" in sys.argv:
        args = sys.argv[1:]
        rounds = int(args[args.index("--rounds") + 1]) if "--rounds" in args else 5
        demo_against(Path(args[args.index("--demo") + 1]), rounds)
        return
    if "--downlink-only" in sys.argv:
        downlink_share()
        return
    end_to_end()
    downlink_share()
    if "--end-to-end-only" in sys.argv:
        return
    simulate(default_scenario(), orbits=0.05)  # warm-up: numba compilation / cache load
    wall, res = _best_of(3, 0)
    t_cutoff = res.summary["insertion"]["t_grr_s"]
    t_sim = float(res.table.column("t_grr_s")[-1].as_py())
    print(f"powered flight: GRR to cutoff {t_cutoff:.1f} s (+ boost navigation to {t_sim:.1f} s) "
          f"in {wall:.3f} s wall -> real-time factor {t_sim / wall:,.0f}x "
          f"(target {POWERED_TARGET:,.0f}x)")
    wall4, res4 = _best_of(3, 4)
    t_sim4 = float(res4.table.column("t_grr_s")[-1].as_py())
    print(f"four-orbit mission: {t_sim4:,.0f} s simulated in {wall4:.3f} s wall -> real-time factor "
          f"{t_sim4 / wall4:,.0f}x (target {MISSION_TARGET:,.0f}x)")


if __name__ == "__main__":
    main()

"""A small, realistic-looking simulator run for the compression tests and benchmark.

Stands in for ``lvdc.simulator`` (being written in parallel) with the same contract: ``RUN/truth.parquet``
holds one row per minor-loop step, ``t_grr_s`` first, flight-program variables named by their
dictionary mnemonics in dictionary units, NaN where a variable was not computed at that step.

What it models, so that each quantity has the character the compression analysis must face:

* a short end-of-boost stretch at the boost minor-loop rate (25/s) followed by orbit at 10/s
  (``sa203-flight-facts.md`` §3: "MLR 25 per s during boost, 10 per s in orbit"), so blocks split;
* navigation words (XS.., XDS.., GX.., XDM..) once per second, NaN in between;
* a circular orbit (radius ``ORBIT_RADIUS_M``, inclination 32°) for position, velocity and gravity;
* measured velocity as accumulated 0.05 m/s accelerometer pulses (lvdc-telemetry.md) of a small
  vent thrust: a staircase;
* gimbal angles: the orbital-rate pitch-over plus an attitude-control limit cycle, read through
  the fine resolver (1 deg = 2016/5.625 units, flight facts §6), i.e. quantized at ~520 LSB;
* guidance commands: smooth orbital-rate pitch and constant yaw/roll with one rate-limited manoeuvre;
* attitude errors = command - gimbal angle (quantized like the gimbal);
* APS signals: bang-bang pulses from the errors beyond a deadband.

Values are rounded to each quantity's LSB (2**(n-25) of its unit), because the flight program holds
them in 26-bit words. Deterministic for a given seed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

ORBIT_RADIUS_M = 6_560_000.0
MU_M3_S2 = 3.986032e14  # AS-206RAM-era Earth GM (order of magnitude is what matters here)
INCLINATION_RAD = np.deg2rad(32.0)
FINE_RESOLVER_PIRAD = (5.625 / 2016.0) / 180.0  # one fine-resolver unit, pirad
ACCEL_PULSE_M_S = 0.05

SCALES = {
    **{m: 14 for m in ("XDM", "YDM", "ZDM", "XDS", "YDS", "ZDS")},
    **{m: 23 for m in ("XS", "YS", "ZS")},
    **{m: 4 for m in ("GX", "GY", "GZ")},
    **{m: 0 for m in ("THETX", "THETY", "THETZ", "CHIX", "CHIY", "CHIZ")},
    **{m: 0 for m in ("ERRP", "ERRY", "ERRR", "APSP", "APSY", "APSR")},
}


def _q(value: np.ndarray, scale: int) -> np.ndarray:
    lsb = 2.0 ** (scale - 25)
    return np.round(value / lsb) * lsb


def make_truth(duration_s: float = 600.0, *, boost_s: float = 20.0, seed: int = 1966) -> pd.DataFrame:
    """The truth table of a synthetic run (see the module docstring)."""
    rng = np.random.default_rng(seed)
    t_boost = np.arange(0.0, boost_s, 1 / 25)
    t_orbit = boost_s + np.arange(0.0, duration_s - boost_s, 1 / 10)
    t = 600.0 + np.concatenate([t_boost, t_orbit])  # s from GRR: orbit insertion near 600 s
    n = t.size
    cols: dict[str, np.ndarray] = {"t_grr_s": t}

    w = np.sqrt(MU_M3_S2 / ORBIT_RADIUS_M**3)
    ph = w * t
    ci, si = np.cos(INCLINATION_RAD), np.sin(INCLINATION_RAD)
    r = ORBIT_RADIUS_M
    pos = np.stack([r * np.cos(ph), r * np.sin(ph) * ci, r * np.sin(ph) * si])
    vel = np.stack([-r * w * np.sin(ph), r * w * np.cos(ph) * ci, r * w * np.cos(ph) * si])
    grav = -MU_M3_S2 / r**3 * pos
    # measured velocity: vent thrust (~2e-4 m/s^2, slowly varying) counted in 0.05 m/s pulses
    dt = np.diff(t, prepend=t[0])
    vent = 2e-4 * (1 + 0.3 * np.sin(t / 97.0))
    acc = np.stack([vent, 0.4 * vent, -0.2 * vent])
    pulses = np.floor(np.cumsum(acc * dt, axis=1) / ACCEL_PULSE_M_S)
    meas = np.array([[7600.0], [120.0], [-40.0]]) + pulses * ACCEL_PULSE_M_S

    # navigation words once per second
    nav = np.zeros(n, dtype=bool)
    nav[np.unique(np.searchsorted(t, np.arange(np.ceil(t[0]), t[-1], 1.0)))] = True
    for j, axis in enumerate("XYZ"):
        for name, arr in ((f"{axis}S", pos[j]), (f"{axis}DS", vel[j]), (f"G{axis}", grav[j]),
                          (f"{axis}DM", meas[j])):
            col = np.full(n, np.nan)
            col[nav] = _q(arr[nav], SCALES[name])
            cols[name] = col

    # guidance commands (pirad): pitch follows the local horizontal, yaw/roll held, one manoeuvre
    chi_y = -0.3 + ph / np.pi - ph[0] / np.pi
    man = np.clip((t - t[0] - 300.0) * 0.0002, 0.0, 0.01)  # rate-limited 0.01 pirad yaw manoeuvre
    chi = {"CHIX": np.full(n, 0.02), "CHIY": chi_y, "CHIZ": 0.001 + man}
    # attitude-control limit cycle (deadband ~0.5 deg = 0.0028 pirad, period ~60-90 s) + jitter
    lc = {
        "X": 0.0028 * np.sin(2 * np.pi * t / 61.0 + 0.3),
        "Y": 0.0020 * np.sin(2 * np.pi * t / 83.0 + 1.1),
        "Z": 0.0024 * np.sin(2 * np.pi * t / 71.0 + 2.0),
    }
    jitter = {a: np.cumsum(rng.normal(0, 2e-6, n)) * 0.05 + rng.normal(0, 4e-6, n) for a in "XYZ"}
    theta = {}
    for a, c in (("X", "CHIX"), ("Y", "CHIY"), ("Z", "CHIZ")):
        true_angle = chi[c] + lc[a] + jitter[a]
        theta[a] = np.round(true_angle / FINE_RESOLVER_PIRAD) * FINE_RESOLVER_PIRAD
        cols[f"THET{a}"] = _q(theta[a], 0)
    for name, arr in chi.items():
        cols[name] = _q(arr, 0)
    errs = {"ERRR": chi["CHIX"] - theta["X"], "ERRP": chi["CHIY"] - theta["Y"], "ERRY": chi["CHIZ"] - theta["Z"]}
    for name, arr in errs.items():
        cols[name] = _q(arr, 0)
    # APS: fire (+/- 0.01 pirad command) while |error| exceeds 0.0022 pirad
    for aps, err in (("APSP", "ERRP"), ("APSY", "ERRY"), ("APSR", "ERRR")):
        e = errs[err]
        cols[aps] = _q(np.where(e > 0.0022, 0.01, np.where(e < -0.0022, -0.01, 0.0)), 0)
    order = ["t_grr_s", "XDM", "YDM", "ZDM", "THETX", "THETY", "THETZ", "CHIX", "CHIY", "CHIZ",
             "XDS", "YDS", "ZDS", "XS", "YS", "ZS", "GX", "GY", "GZ", "ERRP", "ERRY", "ERRR",
             "APSP", "APSY", "APSR"]
    return pd.DataFrame({k: cols[k] for k in order})


def write_run(run_dir: str | Path, duration_s: float = 600.0, *, seed: int = 1966) -> Path:
    """Write ``run_dir/truth.parquet`` (the directory is created) and return the run directory."""
    run = Path(run_dir)
    run.mkdir(parents=True, exist_ok=True)
    make_truth(duration_s, seed=seed).to_parquet(run / "truth.parquet", index=False)
    return run


#: Families of random dpcm blocks the synthetic run does not hold (``bench/bench_dpcm.py --scan``,
#: tests/test_compression_modern.py): the search must reach the whole search's bytes on them too.
SCAN_KINDS = ("gimbal", "phases", "nav", "sparse", "stairs", "wrapped", "pulses")


def scan_signal(rng: np.random.Generator, kind: str, n: int) -> np.ndarray:
    """One random block of the family ``kind`` (LSB, inside the 26-bit sample range)."""
    t = np.arange(n)
    if kind == "gimbal":
        x = 30000 * np.sin(t / rng.uniform(500, 15000)) + np.cumsum(rng.normal(0, rng.uniform(0.1, 2), n)) \
            + rng.normal(0, rng.uniform(0.5, 6), n)
    elif kind == "phases":  # a noisy phase, then a quiet one (boost, then coast)
        cut = int(rng.integers(n // 10, n // 2))
        a = np.cumsum(rng.normal(0, 8, cut))
        x = np.concatenate([a, a[-1] + np.cumsum(rng.normal(0, 0.5, n - cut))]) + rng.normal(0, 2, n)
    elif kind == "nav":  # a position word under constant acceleration
        x = rng.uniform(-500, 500) * t + 0.5 * rng.uniform(-3, 3) * t**2 \
            + np.cumsum(np.cumsum(rng.normal(0, 0.05, n))) + rng.normal(0, 1, n)
    elif kind == "sparse":
        x = np.zeros(n)
        at = rng.choice(n, size=max(1, n // 400), replace=False)
        x[at] = rng.integers(-600, 600, at.size)
        x = np.cumsum(x)
    elif kind == "stairs":  # resolver counts
        x = 520 * np.cumsum(rng.choice([-1, 0, 0, 0, 1], n)) + rng.integers(-3, 4, n)
    elif kind == "wrapped":  # a ramp wrapped modulo a resolver count
        x = (int(rng.integers(100, 1300)) * t) % 520 + rng.integers(-2, 3, n)
    else:  # pulses
        x = 335544 * ((rng.random(n) < 0.003).cumsum() % 3) + rng.integers(-1, 2, n) * (rng.random(n) < 0.01)
    x = np.round(x).astype(np.int64)
    return x // 64 if np.abs(x).max() > 2**29 else x


def scan_blocks(seed: int, count: int):
    """``(index, kind, samples, aperture_lsb, block)`` of ``count`` random blocks: the families in
    turn, 2,000 to 30,000 samples, K of 1, 4 or 30. Deterministic for a given seed."""
    rng = np.random.default_rng(seed)
    for i in range(count):
        kind = SCAN_KINDS[i % len(SCAN_KINDS)]
        n = int(rng.choice([2000, 5000, 8000, 14000, 20300, 30000]))
        k = int(rng.choice([1, 4, 4, 30]))
        yield i, kind, n, k, scan_signal(rng, kind, n)

"""Compiled inner loops of the redundancy-reduction codecs (ZOP, ZOI, FOP, FOI/fan).

Why numba: each of the four 1960s schemes decides whether sample *i* is redundant from state that
sample *i - 1* left behind (the last sent value, the last two reconstructions, the open run's
interval, the fan's slope window). That is a loop-carried dependency, so there is no whole-array
NumPy formulation that is exact; a Python loop runs at ~3 M samples/s at best. ``@njit(cache=True)``
compiles the loop once per machine (the cache lives next to this file) and runs it at several hundred
million samples/s. The reconstruction side *is* vectorized in NumPy where the algorithm allows it
(ZOP, ZOI, FOI are gathers and interpolations); only the closed-loop FOP decoder is a loop.

Everything is integer arithmetic in LSB with ``<=`` comparisons, following section 1.2 of
``shared/reference/compression-anchors.md`` (the exact rules and their error proofs). The
kernels trust their inputs: ``lvdc.compression.codecs`` validates ranges once at the boundary so the
products below cannot overflow int64 (|x| < 2**30, 0 <= K < 2**30, n < 2**31).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def zop_encode(x, k, out_idx):
    """Zero-order predictor, floating aperture: indices of the sent samples into ``out_idx``.

    Sample i is redundant when |x_i - r| <= K_i, r the last sent value; otherwise it is sent and
    the aperture re-centres on it. Returns the number of sent samples.
    """
    n = x.shape[0]
    if n == 0:
        return 0
    out_idx[0] = 0
    m = 1
    r = x[0]
    for i in range(1, n):
        d = x[i] - r
        if d > k[i] or -d > k[i]:
            out_idx[m] = i
            m += 1
            r = x[i]
    return m


@njit(cache=True)
def fop_encode(x, k, out_idx):
    """Closed-loop first-order predictor: indices of the sent samples into ``out_idx``.

    p = 2 x̂_{i-1} - x̂_{i-2} from the *reconstructed* values (which the receiver also has); the
    sample is redundant when |x_i - p| <= K_i (then x̂_i = p), else it is sent (x̂_i = x_i). The
    first two samples are always sent to start the predictor.
    """
    n = x.shape[0]
    if n == 0:
        return 0
    out_idx[0] = 0
    if n == 1:
        return 1
    out_idx[1] = 1
    m = 2
    a = x[0]  # x̂_{i-2}
    b = x[1]  # x̂_{i-1}
    for i in range(2, n):
        p = 2 * b - a
        d = x[i] - p
        a = b
        if d > k[i] or -d > k[i]:
            out_idx[m] = i
            m += 1
            b = x[i]
        else:
            b = p
    return m


@njit(cache=True)
def fop_reconstruct(n, idx, val):
    """Receiver side of FOP: the reconstruction at every tick from the sent (index, value) pairs."""
    out = np.empty(n, dtype=np.int64)
    if n == 0:
        return out
    j = 0
    m = idx.shape[0]
    a = 0
    b = 0
    for i in range(n):
        if j < m and idx[j] == i:
            v = val[j]
            j += 1
        else:
            v = 2 * b - a
        a = b
        b = v
        out[i] = v
    return out


@njit(cache=True)
def zoi_encode(x, k, out_end, out_val):
    """Zero-order interpolator: one (end index, value) pair per run.

    The run's feasible value interval is the intersection of [x_j - K_j, x_j + K_j] over its
    samples; a sample that would empty it closes the run. For a constant K the interval is
    [max - K, min + K] and floor((lo + hi) / 2) = floor((min + max) / 2), i.e. exactly the
    anchors' midrange with the ``max - min <= 2K`` test; the interval form also keeps the bound for
    a time-varying aperture. Returns the number of runs.
    """
    n = x.shape[0]
    if n == 0:
        return 0
    m = 0
    lo = x[0] - k[0]
    hi = x[0] + k[0]
    for i in range(1, n):
        nlo = max(lo, x[i] - k[i])
        nhi = min(hi, x[i] + k[i])
        if nlo <= nhi:
            lo = nlo
            hi = nhi
        else:
            out_end[m] = i - 1
            out_val[m] = (lo + hi) >> 1  # arithmetic shift = floor division by 2
            m += 1
            lo = x[i] - k[i]
            hi = x[i] + k[i]
    out_end[m] = n - 1
    out_val[m] = (lo + hi) >> 1
    return m + 1


@njit(cache=True)
def foi_encode(x, k, out_idx):
    """Fan (first-order interpolator through sent samples): indices of the segment end points.

    Origin (t0, y0) = last sent sample; the slope window [L, U] is kept as exact rationals
    (numerator, positive denominator) so every test is an integer cross-multiplication. A sample
    whose slope from the origin lies in the window narrows it to the slopes that pass within its
    K_i; the first sample outside sends sample i - 1 (the new origin) and is re-tested. The last
    sample is always sent (flush).
    """
    n = x.shape[0]
    if n == 0:
        return 0
    out_idx[0] = 0
    m = 1
    t0 = 0
    y0 = x[0]
    fresh = True
    ln = 0
    ld = 1
    un = 0
    ud = 1
    i = 1
    while i < n:
        d = i - t0
        num = x[i] - y0
        if fresh or (ln * d <= num * ld and num * ud <= un * d):
            hi = num + k[i]
            lo = num - k[i]
            if fresh or hi * ud < un * d:
                un = hi
                ud = d
            if fresh or lo * ld > ln * d:
                ln = lo
                ld = d
            fresh = False
            i += 1
        else:
            out_idx[m] = i - 1
            m += 1
            t0 = i - 1
            y0 = x[i - 1]
            fresh = True
    if out_idx[m - 1] != n - 1:
        out_idx[m] = n - 1
        m += 1
    return m


# ---- tuple-value prediction for the word layout (layout.py) ---------------------------------
# The receiver of a classic block knows every tuple it has already read, so the layout codes each
# tuple's value as its difference from a prediction made from the previous tuples (hold, line or
# parabola through the last one, two or three), which is what makes two tuples fit one 26-bit
# word. Encoder and receiver call the same function on the same exact integers, so they agree.

_P_MIN = -(1 << 25)
_P_MAX = (1 << 25) - 1


@njit(cache=True)
def _predict_tuple(n_hist, ta, va, tb, vb, tc, vc, t, mode):
    """Prediction at tick ``t`` from the last ``n_hist`` (1..3) tuples, newest (tc, vc).

    mode 0 holds vc; mode 1 continues the line through (tb, vb), (tc, vc), rounded half up in
    exact integers; mode 2 continues the parabola through all three (float64, the same operations
    on both sides). Clamped to the 26-bit word so that the residual stays bounded.
    """
    if mode == 0 or n_hist == 1:
        return vc
    g = t - tc
    if mode == 1 or n_hist == 2:
        g2 = tc - tb
        num = 2 * (vc - vb) * g + g2
        p = vc + num // (2 * g2)
    else:
        g2 = float(tc - tb)
        g1 = float(tb - ta)
        d1 = (vc - vb) / g2
        d0 = (vb - va) / g1
        gf = float(g)
        q = vc + gf * d1 + gf * (gf + g2) * (d1 - d0) / (g1 + g2)
        if not q < 3.0e7:  # also catches NaN
            q = 3.0e7
        if q < -3.0e7:
            q = -3.0e7
        p = np.int64(np.floor(q + 0.5))
    if p < _P_MIN:
        return _P_MIN
    if p > _P_MAX:
        return _P_MAX
    return p


@njit(cache=True)
def tuple_residuals(idx, val, ref, mode):
    """Residual of each tuple value against its prediction (history starts at (-1, ref))."""
    m = idx.shape[0]
    out = np.empty(m, dtype=np.int64)
    ta, va, tb, vb, tc, vc = -1, ref, -1, ref, -1, ref
    n_hist = 1
    for i in range(m):
        out[i] = val[i] - _predict_tuple(n_hist, ta, va, tb, vb, tc, vc, idx[i], mode)
        ta, va, tb, vb, tc, vc = tb, vb, tc, vc, idx[i], val[i]
        if n_hist < 3:
            n_hist += 1
    return out


@njit(cache=True)
def tuple_values(idx, resid, is_escape, escape_value, ref, mode):
    """Inverse of :func:`tuple_residuals`; an escaped tuple takes its absolute value instead."""
    m = idx.shape[0]
    out = np.empty(m, dtype=np.int64)
    ta, va, tb, vb, tc, vc = -1, ref, -1, ref, -1, ref
    n_hist = 1
    for i in range(m):
        if is_escape[i]:
            v = escape_value[i]
        else:
            v = _predict_tuple(n_hist, ta, va, tb, vb, tc, vc, idx[i], mode) + resid[i]
        out[i] = v
        ta, va, tb, vb, tc, vc = tb, vb, tc, vc, idx[i], v
        if n_hist < 3:
            n_hist += 1
    return out


@njit(cache=True)
def parse_units(units, unit_bits, value_bits, ext_units):
    """Read delta units (words or 13-bit syllables) into tuples.

    Returns (n_tuples, tick, resid, is_escape, escape_value, status, bad_unit): status 0 when
    every unit was read, 1 when an escape at unit ``bad_unit`` has no room for its extension.
    The extension of an escape is ``ext_units`` units holding the signed 26-bit value, high first.
    """
    n = units.shape[0]
    tb = unit_bits - value_bits
    max_dt = (1 << tb) - 1
    half = 1 << (value_bits - 1)
    tick = np.empty(n, dtype=np.int64)
    resid = np.empty(n, dtype=np.int64)
    is_esc = np.zeros(n, dtype=np.bool_)
    esc_val = np.zeros(n, dtype=np.int64)
    t = -1
    m = 0
    pos = 0
    while pos < n:
        u = units[pos]
        dt = u & max_dt
        dv = (u >> tb) & ((1 << value_bits) - 1)
        if dv >= half:
            dv -= 1 << value_bits
        if dt == 0:
            t += max_dt
            pos += 1
            continue
        t += dt
        tick[m] = t
        if dv == -half:
            if pos + ext_units >= n:
                return m, tick, resid, is_esc, esc_val, 1, pos
            v = 0
            for j in range(ext_units):
                v = (v << unit_bits) | units[pos + 1 + j]
            v &= (1 << 26) - 1
            if v >= 1 << 25:
                v -= 1 << 26
            is_esc[m] = True
            esc_val[m] = v
            resid[m] = 0
            pos += 1 + ext_units
        else:
            resid[m] = dv
            pos += 1
        m += 1
    return m, tick, resid, is_esc, esc_val, 0, -1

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

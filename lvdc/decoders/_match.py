"""Compiled matching of the same LVDC word received by two stations (see decode.find_duplicates).

A sequential greedy pairing (each word of one pass takes the nearest unused word of the other with
the same key): inherently sequential, so compiled with numba rather than looped in Python.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["match_words"]


@njit(cache=True, nogil=True)
def _match(ka, ta, kb, tb, order_b, tol):  # pragma: no cover - compiled
    n_a = ka.size
    used = np.zeros(n_a, np.bool_)
    out = np.full(kb.size, -1, np.int64)
    for jj in range(order_b.size):
        j = order_b[jj]
        k = kb[j]
        lo = np.searchsorted(ka, k, "left")
        hi = np.searchsorted(ka, k, "right")
        best = -1
        best_dt = tol
        for i in range(lo, hi):
            if used[i]:
                continue
            dt = abs(ta[i] - tb[j])
            if dt <= best_dt:
                best_dt = dt
                best = i
        if best >= 0:
            used[best] = True
            out[j] = best
    return out


def match_words(key_a: np.ndarray, t_a: np.ndarray, key_b: np.ndarray, t_b: np.ndarray, tol_s: float):
    """For each word of b, the index into a of its match (same key, |dt| <= tol_s), or -1.

    Returns ``(match, order_a)``: ``match`` indexes ``a`` sorted by (key, time), ``order_a`` is that
    sort order.
    """
    order_a = np.lexsort((t_a, key_a))
    ka = np.ascontiguousarray(key_a[order_a])
    ta = np.ascontiguousarray(t_a[order_a])
    order_b = np.argsort(t_b, kind="stable")
    m = _match(ka, ta, np.ascontiguousarray(key_b), np.ascontiguousarray(t_b), order_b, float(tol_s))
    return m, order_a

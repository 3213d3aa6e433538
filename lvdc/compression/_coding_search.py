"""Compiled search of :func:`lvdc.compression.layout.best_coding` over the coded layout's table thresholds.

For one predictor's (gap, residual) pairs, the coded stream's size at every threshold of
``layout.CODED_MIN_COUNTS``: the ``n_bits`` of ``layout._coded_plan`` summed over the distinct pairs (the Huffman lengths of the
table's counts and the escape's, flattened as ``layout._huffman`` does; the Elias gamma codes of
the table's key steps; the Rice codes of the escaped gaps and residuals), in one compiled call
instead of a few dozen NumPy calls per threshold. Why: the compression buffer chooses the coding
of every block it dumps, and at the demo's few hundred tuples a block the NumPy calls' overhead
was most of ``best_coding``'s time (0.4-0.5 s of ``lvdc demo``, issue 17). ``@njit(cache=True)``
like ``_bitcode.py``, whose Huffman and Rice kernels this calls.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from lvdc.compression._bitcode import MAX_CODE_BITS, best_rice, huffman_lengths


@njit(cache=True)
def _bit_length(v):
    n = 0
    while v > 0:
        v >>= 1
        n += 1
    return n


@njit(cache=True)
def coded_bits_by_threshold(gaps, zz, uniq, inv, cnt, thresholds, header_bits, max_table):
    """Bits of the coded stream at each threshold (int64), -1 where it is not counted.

    ``zz`` is each tuple's zigzag residual, ``uniq``/``inv``/``cnt`` the distinct pair keys
    (ascending) with each tuple's index into them and their counts (``layout._pair_counts``).
    A threshold whose table holds the same pairs as the one before it is not counted (-1): its
    stream is the same and would lose the tie. A table of ``max_table`` entries or more does not
    fit the size field (-1).
    """
    n_thr = thresholds.shape[0]
    n_uniq = uniq.shape[0]
    n = zz.shape[0]
    out = np.full(n_thr, -1, dtype=np.int64)
    seen = -1
    in_tab = np.zeros(n_uniq, dtype=np.bool_)
    for ti in range(n_thr):
        t = thresholds[ti]
        n_tab = 0
        for u in range(n_uniq):
            in_tab[u] = t > 0 and cnt[u] >= t
            if in_tab[u]:
                n_tab += 1
        if n_tab == seen:
            continue
        seen = n_tab
        if n_tab >= max_table:
            continue
        in_count = 0
        counts = np.empty(n_tab + 1, dtype=np.int64)
        gamma = 0
        prev = -1
        j = 0
        for u in range(n_uniq):
            if in_tab[u]:
                counts[j] = cnt[u]
                in_count += cnt[u]
                gamma += 2 * _bit_length(uniq[u] - prev) - 1
                prev = uniq[u]
                j += 1
        n_esc = n - in_count
        if n_esc:
            counts[n_tab] = n_esc
            n_sym = n_tab + 1
        else:
            n_sym = n_tab
        counts = counts[:n_sym]
        # layout._huffman: lengths of the counts sorted ascending, the tree flattened by halving
        # the counts while a codeword is longer than MAX_CODE_BITS. Only the sum of length x count
        # is needed, and it does not depend on the order of equal counts: no argsort
        c = np.sort(counts)
        sorted_counts = c.copy()
        lengths = huffman_lengths(c)
        while lengths.shape[0] and lengths.max() > MAX_CODE_BITS:
            c = (c + 1) // 2
            lengths = huffman_lengths(c)
        coded = 0
        for s in range(n_sym):
            coded += lengths[s] * sorted_counts[s]
        g_bits = 0
        r_bits = 0
        if n_esc:
            eg = np.empty(n_esc, dtype=np.int64)
            ez = np.empty(n_esc, dtype=np.int64)
            e = 0
            for i in range(n):
                if not in_tab[inv[i]]:
                    eg[e] = gaps[i] - 1
                    ez[e] = zz[i]
                    e += 1
            g_bits = best_rice(eg)[1]
            r_bits = best_rice(ez)[1]
        out[ti] = header_bits + gamma + 5 * n_tab + coded + g_bits + r_bits
    return out

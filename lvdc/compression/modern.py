"""A modern error-bounded codec: closed-loop quantized prediction + adaptive binary range coding.

This is the near-lossless DPCM recipe that the compression anchors (section 4.1) name as the way to
approach the error-bounded floor ``H(residual) - log2(2K+1)``: SZ, LFZip and JPEG-LS work the same way.

1. **Closed-loop prediction** from the *reconstructed* samples x̂ (which the receiver has):
   hold (``p_i = x̂_{i-1}``), slope over a look-back L
   (``p_i = x̂_{i-1} + round((x̂_{i-1} - x̂_{i-1-L}) / L)``) or the parabola through x̂ at L and 2L
   ticks back, chosen per block from :data:`PREDICTORS` by trial. A long look-back follows a ramp
   or an orbit's curvature without amplifying the reconstruction noise, which is why closed-loop
   second differences (FOP, DPCM2) lose on noisy channels (anchors section 5.2) while this does not.
2. **Uniform quantization** of the residual with step ``2K_i + 1``:
   ``q_i = floor((x_i - p_i + K_i) / (2K_i + 1))``, ``x̂_i = p_i + q_i (2K_i + 1)``, hence
   ``|x_i - x̂_i| <= K_i`` exactly, in integers. ``K = 0`` is lossless. The encoder also tries
   up to two *smaller* apertures K' whose step 2K'+1 divides a common sample-to-sample change
   (a smaller aperture never breaks the bound): on lattice-valued channels (resolver counts of
   ~520 LSB) an aligned step stops the reconstruction error from wandering between two quantizer
   cells, which saves more than the wider aperture would. The K' used is recorded in the block.
3. **Entropy coding** of ``q`` with an adaptive binary range coder (the carry-propagating
   "low/range/cache" coder used by LZMA, 32-bit range) with 15-bit probabilities, each the mean
   of a fast and a slow estimator. Each ``q`` is binarized as a zero flag, optional "repeat the
   last non-zero q / its negative" flags (they pay on APS pulses), a sign and an Exp-Golomb
   magnitude: a unary class with adaptive bins, then the mantissa through a bit tree (context =
   the bits so far, top 10 bits), which learns the exact magnitudes of lattice-valued residuals
   (resolver steps of ~520 LSB, accelerometer pulses).
4. **Coder switches**, chosen per block by trial and stored in the header's ``flags``: the
   repeat flags (bit 0); the *context mode* (bits 1-2): 0 = magnitudes of the two previous q for
   the zero flag and the previous sign for the sign, 1 = the signs of the last four q for the
   zero, repeat and sign decisions (learns a limit cycle's ``+, -, 0, 0, 0``), 2 and 3 = *every*
   decision hashed with the exact values of the last two / three q (the next residual of a ramp
   wrapped modulo a resolver count, i.e. an attitude error or APS signal, is nearly fixed by the
   previous few); and the *adaptation rate* (bits 3-4, :data:`RATES`), whose estimators count
   (move by 1/(n + 2)) while a context is young. Predictor, aperture and repeat flags are searched
   with mode 1 at rate 0, then modes 2 and 3 at rate 1 (with and without the repeat flags) are
   tried with the winner's predictor and aperture.

   Why this coder rather than a static rANS or Golomb-Rice: it needs no frequency table in the
   header (headers dominate short blocks, anchors section 4.2 item 6), it adapts to the drifting
   statistics of a flight (boost vs orbit), its contexts let it go *below* the zero-order entropy
   H0 of ``q``, and a binary coder is exact and short to implement. Golomb-Rice cannot spend less
   than 1 bit per sample, which the floor often is below.

The encoder, quantizer and coder loops are ``numba`` compiled (inherently sequential: each
prediction depends on the previous reconstruction, each coded bit on the coder state).

The block is laid out in 26-bit words like the classic codecs (``layout.py``): the same six header
words (``codec = dpcm``, the ``value_bits`` field holds the predictor index, ``flags`` the coder
switches, ``reference`` is ``x_0``), then ``n_changes``, ``(index, K)`` pairs for
every aperture change (one pair for a constant aperture: the receiver needs ``K_i`` to rebuild
the quantizer), the payload byte count, and the range-coder bytes packed big-endian into 26-bit
words.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np
from numba import njit

from lvdc.compression.codecs import as_aperture_array, as_samples
from lvdc.compression.layout import DATA_FIELD_BITS, N_HEADER_WORDS, BlockHeader
from lvdc.errors import CompressionError

__all__ = ["PREDICTORS", "DpcmCompressed", "dpcm_encode", "dpcm_reconstruct", "pack_dpcm", "unpack_dpcm"]

#: Predictors the encoder tries per block, as (order, look-back L): order 0 holds the previous
#: reconstruction; order 1 extrapolates the slope over the last L ticks; order 2 the parabola
#: through the reconstructions L and 2L ticks back; order 3 is a *ramp*: a straight line with a
#: fractional slope, anchored at the last tick where q was non-zero (slope re-estimated there over
#: L ticks), so a ramp of 1265.6 LSB/tick is followed without the 0.4 LSB/tick drift an integer
#: slope would accumulate; order 4 is the same ramp re-fitted at each correction to the last L
#: reconstructions (through the window's mean, so the anchor is not at the aperture's edge).
#: The header stores the index into this tuple.
PREDICTORS: tuple[tuple[int, int], ...] = (
    (0, 0),
    (1, 1), (1, 2), (1, 4), (1, 8), (1, 16), (1, 32), (1, 64),
    (2, 2), (2, 4), (2, 8), (2, 16), (2, 32), (2, 64),
    (3, 1), (3, 4), (3, 16), (3, 64), (3, 256), (3, 1024),
    (4, 16), (4, 64), (4, 256), (4, 1024),
)
# (3, 1) predicts exactly as (1, 1) does: a ramp with a look-back of one tick re-anchors at every
# correction with the slope of the last step, which is (1, 1)'s slope, and between corrections both
# extrapolate the same line (rec[i] = p when q = 0); the integer roundings agree, (2 d s + 1) >> 1
# = d s. The estimate-ranked search estimates and codes it once, as (1, 1) (issue 17).
_SLOPE_1 = PREDICTORS.index((1, 1))
_RAMP_1 = PREDICTORS.index((3, 1))
#: The order in which a block's candidates are estimated: those that won fixture blocks first (hold
#: on the attitude and APS channels, the parabolas on the navigation words, the window fit on the
#: gimbal angles), so the bounds that drop the others part-way (:func:`_estimate_all`) are tight
#: early; the order changes no estimate and no choice.
_ESTIMATE_ORDER = tuple(PREDICTORS.index(p) for p in (
    (0, 0), (2, 16), (1, 1), (4, 16), (2, 8), (4, 64), (1, 2), (2, 4), (2, 32), (1, 4), (3, 16),
    (3, 4), (1, 8), (2, 2), (1, 16), (2, 64), (1, 32), (3, 64), (1, 64), (3, 1), (4, 256),
    (3, 256), (3, 1024), (4, 1024),
))
_ESTIMATE_RANK = {pi: r for r, pi in enumerate(_ESTIMATE_ORDER)}
#: On long blocks, predictors coded over the whole block: the best ones on three probe stretches
#: of ``_PROBE_SAMPLES`` samples each.
N_FULL_TRIALS = 4
_PROBE_SAMPLES = 2048
#: The default search (:func:`_code_by_estimate`) ranks every (aperture, predictor) pair by an
#: estimate, re-estimates the best ``N_FINALISTS`` on the whole block and codes the best
#: ``N_CODED_FINALISTS`` of them whole; blocks longer than ``LONG_BLOCK_SAMPLES`` code only the
#: best estimate whole, the coders chosen on three stretches of ``_CODER_PROBE_SAMPLES``.
LONG_BLOCK_SAMPLES = 65_536
N_FINALISTS = 2
N_PER_VARIANT = 2
#: On a long block, the pairs of best estimate whose probes are coded.
N_PROBES_CODED = 8
#: Blocks up to this length are ranked by the estimate over the whole block, longer ones on probes.
_ESTIMATE_WHOLE_SAMPLES = 8 * 2048  # the probe (3 x 2048) >= 3/8 of the block: estimate it whole (issue 17)
#: On a long block, the second finalist is also coded whole when its whole-block estimate is
#: within this fraction of the first's (the estimate misranks near-ties on sparse channels).
_NEAR_TIE = 0.15
_CODER_PROBE_SAMPLES = 8192
#: Blocks of ``_ESTIMATE_WHOLE_SAMPLES`` to ``LONG_BLOCK_SAMPLES``: the other coders are tried on
#: the probes first and coded whole only within this fraction of the base coder's probe bytes.
_CODER_SCREEN_MARGIN = 0.10
#: Blocks up to ``LONG_BLOCK_SAMPLES``: where the winner's coder saves more than this fraction of
#: the base coder's bytes, the other finalists try that coder too.
_CODER_REORDERS = 0.15
#: The probes' best pairs by the shaped estimate also re-estimated whole (blocks up to
#: ``LONG_BLOCK_SAMPLES``), and how many by it are coded: ``N_SHAPED_SMALL`` when the best shaped
#: estimate is under ``SMALL_PAYLOAD_BYTES`` (coding is cheap there and the estimates err most).
N_SHAPED_PROBES = 4
N_SHAPED_STRETCHES = 5  # the same on a probe's stretches each on its own (blocks up to LONG_BLOCK_SAMPLES)
#: Blocks of ``_ESTIMATE_WHOLE_SAMPLES`` to ``LONG_BLOCK_SAMPLES``: the probes' best pairs by the
#: first estimate re-estimated whole, with each aperture's best ``N_PER_VARIANT``.
N_REESTIMATED = 4
#: More candidates than this sharing the best estimates of a probe's stretches: they rank nothing.
_MAX_TIED = 4
#: The screen of the reduced apertures' other predictors (heuristic): dropped once both estimates'
#: entropy parts so far, projected to the block (from 1/``_SCREEN_FROM`` of it on), plus the
#: learning charges paid so far reach ``_SCREEN_PROJECTED`` times the best (issue 17: wrapped ramps,
#: where the aligned aperture changes the ranking; 0.9 from 1/16, and 1.0 from 1/8, dropped winners).
_SCREEN_PROJECTED = 1.3
_SCREEN_FROM = 8
#: The reduced (aligned) apertures are estimated with the given aperture's best few predictors by
#: each estimate first, then with the others behind a screen (``_SCREEN_PROJECTED``).
N_PER_APERTURE = 4
N_SHAPED = 2
N_SHAPED_SMALL = 4
SMALL_PAYLOAD_BYTES = 1000

_PROB_BITS = 15  # probabilities of a 0 bit, in 1/32768
_PROB_ONE = 1 << _PROB_BITS
_PROB_MIN = 64  # coded probabilities are clamped to [64, 32704]/32768: <= 9 bits per decision
_TOP = 1 << 24
_MASK32 = 0xFFFFFFFF
_N_UNARY = 40
_TREE_BITS = 10  # mantissa bits coded with a bit tree (learns the exact magnitudes)
_N_MANT = (1 << _TREE_BITS) + _N_UNARY
# flat context layout: zero flag (9: the two previous |q|), sign (3: previous sign), repeat flags
# (2 x 2), unary class (3 x 40), mantissa (40 x 1064); then context mode 1's sign-history contexts
# (zero flag, 2 repeat flags, sign: 81 each); modes 2 and 3 add a hashed table after all these.
_CTX_ZERO = 0
_CTX_SIGN = 9
_CTX_REP = 12
_CTX_UNARY = 16
_CTX_MANT = _CTX_UNARY + 3 * _N_UNARY
_HIST_LEN = 4  # context mode 1: signs of the last 4 q
_N_HIST = 3**_HIST_LEN
_CTX_HZERO = _CTX_MANT + _N_UNARY * _N_MANT
_CTX_HREP = _CTX_HZERO + _N_HIST
_CTX_HSIGN = _CTX_HREP + 2 * _N_HIST
_N_CTX = _CTX_HSIGN + _N_HIST
_HASH_SIZE = 262139  # prime: hashed contexts of context modes 2 and 3

#: Probability adaptation rates selectable per block (bits 3-4 of the coder flags), as
#: ``(fast, slow, counting)``: each probability is the mean of two estimators that move by
#: 2^-fast and 2^-slow of the way to each coded bit; with ``counting``, after n bits in a context,
#: by 1/min(n + 2, 2^shift) instead (a new context learns at once, like a count).
#: The encoder tries rates 0 and 1; 2 and 3 (3 is the fixed-rate coder used before) decode too.
RATES: tuple[tuple[int, int, int], ...] = ((3, 5, 1), (2, 5, 1), (4, 6, 1), (4, 7, 0))
# per rate: the divisors 2^fast and 2^slow, the count at which counting stops, and the offset added
# to the count (2 when counting; 2^slow for fixed rates, so the divisors apply from the start)
_RATES_ARR = np.array(
    [(1 << f, 1 << s, (1 << s) if c else 0, 2 if c else 1 << s) for f, s, c in RATES], dtype=np.int64
)
_RECIP = np.array([0] + [(1 << 16) // d for d in range(1, 257)], dtype=np.int64)  # 2^16 // d
#: Coder flags: bit 0 repeat flags, bits 1-2 context mode, bits 3-4 rate (bit 5 unused).
_N_CODERS = 32
_BASE_CODER = 1 << 1  # tried with every predictor and aperture: context mode 1, rate 0
# then with the winner's predictor and aperture: modes 2 and 3 at rate 1, with and without repeat flags
_ALT_CODERS = tuple(rep | (cm << 1) | (1 << 3) for cm in (2, 3) for rep in (0, 1))
_RAMP_REBASE = 1 << 20  # the ramp re-anchors at least this often (keeps products inside int64)
_WINDOW_REBASE = 1 << 16  # the same for the window-fit ramp (its sums are larger)
_MAX_ALIGNED_APERTURE_LSB = 256  # largest reduced aperture tried for lattice alignment


# ---- range coder (compiled) ---------------------------------------------------------------


@njit(cache=True, inline="always")
def _new_model(cm):
    m = np.full((_N_CTX + (_HASH_SIZE if cm >= 2 else 0), 3), _PROB_ONE // 2, dtype=np.int64)
    m[:, 2] = 0
    return m


def new_workspace():
    """The encoder's model workspace (lazy model set-up, issue 17): a context not yet seen in a
    trial (its generation stamp, column 3, is not the trial's) starts at probability 1/2 with no
    bits counted, exactly as in a fresh :func:`_new_model`. One workspace serves every trial of a
    block, so a trial no longer fills the ~43,000 fixed contexts (and 262,139 hashed ones for
    modes 2 and 3) before coding: that set-up dominated blocks of a few thousand samples.

    It holds every context of every mode, generation stamps at 0 (a
    trial's generation is >= 1, so every context starts fresh). ``np.zeros`` maps zeroed pages
    lazily: a block that never uses the hashed contexts never touches them."""
    return np.zeros((_N_CTX + _HASH_SIZE, 4), dtype=np.int64)


@njit(cache=True, inline="always")
def _prob0(P, ctx):
    p = (P[ctx, 0] + P[ctx, 1]) >> 1
    return min(max(p, _PROB_MIN), _PROB_ONE - _PROB_MIN)


@njit(cache=True, inline="always")
def _adapt(P, ctx, bit, sh):
    # Each estimator moves by ~1/(n + 2) of the way while it has seen few bits (n = bits seen in
    # this context), then by its fixed rate 2^-shift: a new context learns at once (as a count
    # would), an old one averages. 1/d is applied as a multiplication by _RECIP[d] = 2^16 // d.
    n = P[ctx, 2]
    if n < sh[2]:
        P[ctx, 2] = n + 1
    rf = _RECIP[min(n + sh[3], sh[0])]
    rs = _RECIP[min(n + sh[3], sh[1])]
    if bit == 0:
        P[ctx, 0] += ((_PROB_ONE - P[ctx, 0]) * rf) >> 16
        P[ctx, 1] += ((_PROB_ONE - P[ctx, 1]) * rs) >> 16
    else:
        P[ctx, 0] -= (P[ctx, 0] * rf) >> 16
        P[ctx, 1] -= (P[ctx, 1] * rs) >> 16


@njit(cache=True, inline="always")
def _shift_low(st, out):
    # st = [low, range, cache, cache_size, pos]; carry propagation as in LZMA's range encoder
    st[0] = _shift_low_v(st[0], st, out)


@njit(cache=True, inline="always")
def _shift_low_v(low, st, out):
    """:func:`_shift_low` with ``low`` held by the caller (a local, not ``st[0]``): the coder's
    low and range live in registers through the loop (issue 17: 4x fewer cycles per bit)."""
    if low < 0xFF000000 or low >= (1 << 32):
        carry = low >> 32
        temp = st[2]
        while True:
            out[st[4]] = (temp + carry) & 0xFF
            st[4] += 1
            temp = 0xFF
            st[3] -= 1
            if st[3] == 0:
                break
        st[2] = (low >> 24) & 0xFF
    st[3] += 1
    return (low & 0x00FFFFFF) << 8


@njit(cache=True, inline="always")
def _dec_bit(st, buf, P, ctx, sh):
    # st = [range, code, pos]
    bound = (st[0] >> _PROB_BITS) * _prob0(P, ctx)
    if st[1] < bound:
        st[0] = bound
        bit = 0
    else:
        st[1] -= bound
        st[0] -= bound
        bit = 1
    _adapt(P, ctx, bit, sh)
    while st[0] < _TOP:
        st[0] <<= 8
        b = buf[st[2]] if st[2] < buf.shape[0] else 0
        st[2] += 1
        st[1] = ((st[1] << 8) | b) & _MASK32
    return bit


@njit(cache=True, inline="always")
def _contexts(cm, q1, q2, hist):
    """(zero-flag, first repeat-flag, sign) contexts of the next q in context modes 0 and 1.

    Context mode 0: the magnitudes of the two previous q (zero flag), whether the previous q was 0
    (repeat flags), the previous sign (sign). Context mode 1: the signs of the last
    ``_HIST_LEN`` q (``hist``, base 3) for all three, which learns periodic patterns such as a
    limit cycle's ``+, -, 0, 0, 0``. (Modes 2 and 3 hash every decision, see :func:`_hx`.)
    """
    if cm == 1:
        return _CTX_HZERO + hist, _CTX_HREP + 2 * hist, _CTX_HSIGN + hist
    zc = _CTX_ZERO + min(abs(q1), 2) * 3 + min(abs(q2), 2)
    rc = _CTX_REP + (2 if q1 == 0 else 0)
    sc = _CTX_SIGN + (1 if q1 > 0 else (2 if q1 < 0 else 0))
    return zc, rc, sc


@njit(cache=True, inline="always")
def _next_hist(hist, q):
    return (hist * 3 + (1 if q > 0 else (2 if q < 0 else 0))) % _N_HIST


@njit(cache=True, inline="always")
def _next_key(key, q, cm):
    """Value-history key of context modes 2 (the last two q) and 3 (the last three), exact for
    |q| < 1024 (larger q share the clipped value)."""
    qc = min(max(q, -1023), 1023) + 1023
    return (key * 2048 + qc) % (1 << (11 * cm))


@njit(cache=True, inline="always")
def _hx(cm, key, d, ctx):
    """Context of decision ``d`` (its index in the flat layout of mode 0): unchanged in modes 0 and
    1; in modes 2 and 3 a hash of ``(d, key)`` into a table after the fixed contexts, so that every
    decision is learned per exact value history (a lattice-valued residual's next value is often
    nearly determined by the previous two or three: limit cycles, wrapped ramps)."""
    if cm < 2:
        return ctx
    return _N_CTX + ((key % 65521) * 65537 + d * 7919) % _HASH_SIZE


# The encoder keeps the hashed contexts of modes 2 and 3 at row _N_CTX + (h * _HASH_INV) %
# _HASH_SIZE instead of _N_CTX + h (h = _hx's hash): a bijection of the table (_HASH_SIZE is prime),
# so every context learns exactly as before and the bytes are the same, but the decisions of one
# symbol, whose hashes are 7919 apart, land on consecutive rows: (A + 7919 d) * 7919^-1 = A' + d.
# Issue 17: a mode 2/3 trial touched a random cache line of the 8 MB table for every decision
# (130-220 ns a sample against 75-90 for mode 1).
_HASH_INV = pow(7919, -1, _HASH_SIZE)


@njit(cache=True, inline="always")
def _hx_base(cm, key):
    """The row offset of a symbol's hashed contexts in the encoder's layout (see ``_HASH_INV``)."""
    if cm < 2:
        return 0
    return ((key % 65521) * 65537 % _HASH_SIZE) * _HASH_INV % _HASH_SIZE


@njit(cache=True, inline="always")
def _hxp(cm, hb, d, ctx):
    """:func:`_hx` in the encoder's layout: the row of decision ``d`` (< ``_HASH_SIZE``) of the
    symbol whose :func:`_hx_base` is ``hb``."""
    if cm < 2:
        return ctx
    r = hb + d
    if r >= _HASH_SIZE:
        r -= _HASH_SIZE
    return _N_CTX + r


@njit(cache=True, inline="always")
def _dec_symbol(st, buf, P, sh, cm, q1, q2, rep, hist, key):
    a1 = abs(q1)
    zc, rc, sc = _contexts(cm, q1, q2, hist)
    if _dec_bit(st, buf, P, _hx(cm, key, 0, zc), sh) == 0:
        return 0
    if rep != 0:
        if _dec_bit(st, buf, P, _hx(cm, key, 1, rc), sh) == 1:
            return rep
        if _dec_bit(st, buf, P, _hx(cm, key, 2, rc + 1), sh) == 1:
            return -rep
    neg = _dec_bit(st, buf, P, _hx(cm, key, 3, sc), sh) == 1
    uc = _CTX_UNARY + min(a1, 2) * _N_UNARY
    c = 0
    while True:
        u = min(c, _N_UNARY - 1)
        if _dec_bit(st, buf, P, _hx(cm, key, _CTX_UNARY + u, uc + u), sh) == 0:
            break
        c += 1
    mc = _CTX_MANT + min(c, _N_UNARY - 1) * _N_MANT
    mag = 1
    for j in range(c):
        slot = mag if j < _TREE_BITS else (1 << _TREE_BITS) + j
        mag = (mag << 1) | _dec_bit(st, buf, P, _hx(cm, key, mc + slot, mc + slot), sh)
    return -mag if neg else mag


# ---- closed-loop prediction (compiled) ----------------------------------------------------


@njit(cache=True, inline="always")
def _predict(a, b, c, anc, s0, s1, s2, s3, s4, i, order, look, lsh):
    """Prediction of sample i from reconstructions rec[:i].

    Scalars only (issue 17: in numba a helper taking arrays pays reference counts per call, so
    the loops read ``a = rec[i - 1]``, ``b = rec[max(i - 1 - look, 0)]``,
    ``c = rec[max(i - 1 - 2 look, 0)]``, ``anc = anc`` and ``s0..s4 = pst[0..4]`` for it,
    :func:`_encode_kernel`).

    pst is the ramp state: order 3 ``[anchor, num, den, -, -]``; order 4
    ``[anchor, A, B, den, h]`` for the line ``(A + (2 (i - anchor) + 2h - 1) B) / den``.
    ``lsh`` is log2 of the look-back when it is a power of two (every look-back of
    :data:`PREDICTORS`), else -1: the steady-state divisions by a power of two are then shifts,
    which floor as ``//`` does (issue 17: a 64-bit division in the closed loop's chain costs
    several cycles per sample).
    """
    if order == 0 or i < 2:
        return a
    if order == 4:
        num = s1 + (2 * (i - s0) + 2 * s4 - 1) * s2
        if lsh > 0 and 2 * s4 == look:  # 2 * den = 4 h**2 = look**2
            return (2 * num + s3) >> (2 * lsh)
        return (2 * num + s3) // (2 * s3)
    if order == 3:
        d = i - s0
        if lsh >= 0 and s2 == look:
            return anc + ((2 * d * s1 + s2) >> (lsh + 1))
        return anc + (2 * d * s1 + s2) // (2 * s2)
    if order == 2 and i - 1 - 2 * look >= 0:
        # parabola through (0, a), (-L, b), (-2L, c), evaluated at +1
        num = look * (3 * a - 4 * b + c) + (a - 2 * b + c)
        den = 2 * look * look
        if lsh >= 0:
            return a + ((2 * num + den) >> (2 * lsh + 2))
        return a + (2 * num + den) // (2 * den)
    ll = min(look, i - 1)
    d = a - b  # b = rec[i - 1 - ll]
    if lsh >= 0 and ll == look:
        return a + ((2 * d + ll) >> (lsh + 1))
    return a + (2 * d + ll) // (2 * ll)


@njit(cache=True, inline="always")
def _log2_exact(v):
    """log2 of v if v is a power of two (v >= 1), else -1."""
    if v < 1 or (v & (v - 1)) != 0:
        return -1
    r = 0
    while (1 << r) < v:
        r += 1
    return r


@njit(cache=True, inline="always")
def _after(rec, i, order, look, pst, q, cs):
    """Update the ramp state after sample i (both ends run this identically).

    cs holds running sums of the reconstructions (cs[i] = rec[0] + ... + rec[i]).
    """
    if order == 4 and (q != 0 or i - pst[0] >= _WINDOW_REBASE):
        # Re-fit the line to the last 2h reconstructions (means of the two halves): its anchor is
        # the window's mean, where the reconstruction errors (spread over [-K, K]) average out,
        # instead of the just-corrected sample, which sits at the edge of the aperture.
        h = min(look // 2, (i + 1) // 2)
        pst[0] = i
        pst[4] = h
        if h == 0:
            pst[1] = rec[i]
            pst[2] = 0
            pst[3] = 1
        else:
            lo = i - 2 * h  # cs index before the window (may be -1)
            before = cs[lo] if lo >= 0 else 0
            sum1 = cs[i - h] - before
            sum2 = cs[i] - cs[i - h]
            pst[1] = (sum1 + sum2) * h
            pst[2] = sum2 - sum1
            pst[3] = 2 * h * h
        return
    if order == 3 and (q != 0 or i - pst[0] >= _RAMP_REBASE):
        ll = min(look, i)
        pst[0] = i
        pst[1] = rec[i] - rec[i - ll] if ll > 0 else 0
        pst[2] = max(ll, 1)


@njit(cache=True, inline="always")
def _after_scalars(order, look, i, q, s0, s1, s2, s3, s4, rec_i, rec_back, cs_i, cs_mid, cs_lo):
    """:func:`_after` on the ramp state held in scalars ``s0..s4`` (``pst[0..4]``); returns the new
    state. The caller loads ``rec_i = rec[i]``, ``rec_back = rec[i - min(look, i)]``, ``cs_i =
    cs[i]``, ``cs_mid = cs[i - h]`` and ``cs_lo = cs[i - 2h]`` (0 before the block), ``h =
    min(look // 2, (i + 1) // 2)``, and calls it when ``order >= 3`` and ``q != 0`` or the
    anchor is ``_WINDOW_REBASE`` old. Issue 17: scalars in and out, because in numba a helper
    that takes arrays pays reference counts on every call, inlined or not (order 3 and 4
    estimates were 3-4x slower than the others on dense channels)."""
    if order == 4:
        h = min(look // 2, (i + 1) // 2)
        if h == 0:
            return i, rec_i, 0, 1, 0
        sum1 = cs_mid - cs_lo
        sum2 = cs_i - cs_mid
        return i, (sum1 + sum2) * h, sum2 - sum1, 2 * h * h, h
    if q != 0 or i - s0 >= _RAMP_REBASE:
        ll = min(look, i)
        return i, (rec_i - rec_back if ll > 0 else 0), max(ll, 1), s3, s4
    return s0, s1, s2, s3, s4


@njit(cache=True, inline="always")
def _coder_switches(coder):
    """The coder switches of a block's flags: repeat flags on, context mode, adaptation shifts."""
    return (coder & 1) != 0, (coder >> 1) & 3, _RATES_ARR[(coder >> 3) & 3].copy()


@njit(cache=True, inline="always")
def _loop_start(rec, n, order):
    """Predictor state and running sums of the reconstruction, as both ends start (rec[0] set)."""
    pst = np.array([0, 0, 1, 1, 0], dtype=np.int64)
    cs = np.empty(max(n, 1), dtype=np.int64)
    cs[0] = rec[0]
    if order == 4:
        pst[1] = rec[0]
        pst[2] = 0
    return pst, cs


@njit(cache=True, inline="always")
def _ramp_start(x0, order):
    """The ramp state ``s0..s4`` of :func:`_loop_start`'s ``pst`` as scalars."""
    if order == 4:
        return 0, x0, 0, 1, 0
    return 0, 0, 1, 1, 0


@njit(cache=True, inline="always")
def _next_context(q, q1, rep, hist, key, use_rep, cm):
    """The coder's context after symbol q: (q1, q2, rep, hist, key) for the next symbol."""
    if q != 0 and use_rep:
        rep = q
    hist = _next_hist(hist, q)
    if cm >= 2:
        key = _next_key(key, q, cm)
    return q, q1, rep, hist, key


@njit(cache=True)
def _encode_kernel(x, k, order, look, coder, out, P, gen, limit):
    """Quantize closed-loop and range-code; returns the number of bytes written into ``out``.

    A trial that has written ``limit`` bytes stops there and returns what it wrote (>= ``limit``;
    ``out`` is then not a payload): the search passes the best trial's bytes, which a trial that
    reached them can no longer beat (issue 17), so its choice is the same as with no limit.

    ``coder`` packs the coder switches as in the block's flags: bit 0 repeat flags, bits 1-2 the
    context mode, bits 3-4 the index into :data:`RATES`. ``P`` is the model workspace
    (:func:`new_workspace`) and ``gen`` this trial's generation: it must differ from every
    generation used before on ``P`` (the contexts then start fresh, see :func:`new_workspace`).
    """
    n = x.shape[0]
    if n == 0:
        return 0
    use_rep, cm, rates = _coder_switches(coder)
    r_fast, r_slow, r_limit, r_offset = rates[0], rates[1], rates[2], rates[3]
    dc = np.empty(2 * _N_UNARY + 8, dtype=np.int64)  # one q's decisions: <= 71 (see dpcm_encode)
    db = np.empty(2 * _N_UNARY + 8, dtype=np.int64)
    st = np.array([0, _MASK32, 0, 1, 0], dtype=np.int64)
    low = 0
    rng = _MASK32
    cache = 0  # st[2..4] of _shift_low: the byte held back for a carry, the bytes pending, bytes out
    pending = 1
    pos = 0
    rec = np.empty(n, dtype=np.int64)
    rec[0] = x[0]
    cs = np.empty(n, dtype=np.int64)
    cs[0] = rec[0]
    key_mask = (1 << (11 * cm)) - 1
    hb = _hx_base(cm, 0)
    s0, s1, s2, s3, s4 = _ramp_start(x[0], order)
    lsh = _log2_exact(look)
    q1 = 0
    q2 = 0
    rep = 0
    hist = 0
    key = 0
    for i in range(1, n):
        p = _predict(
            rec[i - 1], rec[max(i - 1 - look, 0)], rec[max(i - 1 - 2 * look, 0)], rec[s0],
            s0, s1, s2, s3, s4, i, order, look, lsh,
        )
        s = 2 * k[i] + 1
        q = (x[i] - p + k[i]) // s  # floor: x - (p + q s) lies in [-K, K]
        rec[i] = p + q * s
        # The binary decisions of q as (context, bit) into dc, db, in the order _dec_symbol reads
        # them: the zero flag; where rep (the last non-zero q, 0 before the first) is set, "q ==
        # rep" and "q == -rep" (a repeated step, a resolver count or an APS pulse switching on and
        # off, costs a fraction of a bit); then the sign, the unary class c of |q| and its c
        # mantissa bits. Written out here, not in a helper: in numba every call of a helper that
        # takes arrays pays a reference-count pair, inlined or not (issue 17: 20-50 % of a trial).
        zc, rc, sc = _contexts(cm, q1, q2, hist)
        dc[0] = _hxp(cm, hb, 0, zc)
        m = 1
        if q == 0:
            db[0] = 0
        else:
            db[0] = 1
            done = False
            if rep != 0:
                # "q == rep" and "q == -rep" first: a repeated step costs a fraction of a bit
                dc[1] = _hxp(cm, hb, 1, rc)
                m = 2
                if q == rep:
                    db[1] = 1
                    done = True
                else:
                    db[1] = 0
                    dc[2] = _hxp(cm, hb, 2, rc + 1)
                    m = 3
                    if q == -rep:
                        db[2] = 1
                        done = True
                    else:
                        db[2] = 0
            if not done:
                # the sign, the unary class c of |q|, its c mantissa bits (a bit tree for the top bits)
                dc[m] = _hxp(cm, hb, 3, sc)
                db[m] = 1 if q < 0 else 0
                m += 1
                mag = abs(q)
                c = 0
                while (mag >> (c + 1)) != 0:
                    c += 1
                uc = _CTX_UNARY + min(abs(q1), 2) * _N_UNARY
                for j in range(c + 1):
                    u = min(j, _N_UNARY - 1)
                    dc[m] = _hxp(cm, hb, _CTX_UNARY + u, uc + u)
                    db[m] = 1 if j < c else 0
                    m += 1
                mc = _CTX_MANT + min(c, _N_UNARY - 1) * _N_MANT
                for j in range(c):
                    slot = (mag >> (c - j)) if j < _TREE_BITS else (1 << _TREE_BITS) + j
                    dc[m] = _hxp(cm, hb, mc + slot, mc + slot)
                    db[m] = (mag >> (c - 1 - j)) & 1
                    m += 1
        for j in range(m):
            # one binary decision, the model set up lazily (see new_workspace) and updated as _adapt does
            ctx = dc[j]
            if P[ctx, 3] != gen:
                P[ctx, 0] = _PROB_ONE // 2
                P[ctx, 1] = _PROB_ONE // 2
                P[ctx, 2] = 0
                P[ctx, 3] = gen
            p0 = P[ctx, 0]
            p1 = P[ctx, 1]
            bound = (rng >> _PROB_BITS) * min(max((p0 + p1) >> 1, _PROB_MIN), _PROB_ONE - _PROB_MIN)
            cnt = P[ctx, 2]
            if cnt < r_limit:
                P[ctx, 2] = cnt + 1
            rf = _RECIP[min(cnt + r_offset, r_fast)]
            rs = _RECIP[min(cnt + r_offset, r_slow)]
            if db[j] == 0:
                rng = bound
                P[ctx, 0] = p0 + (((_PROB_ONE - p0) * rf) >> 16)
                P[ctx, 1] = p1 + (((_PROB_ONE - p1) * rs) >> 16)
            else:
                low += bound
                rng -= bound
                P[ctx, 0] = p0 - ((p0 * rf) >> 16)
                P[ctx, 1] = p1 - ((p1 * rs) >> 16)
            while rng < _TOP:
                # _shift_low_v written out, its state in locals (a call taking arrays pays
                # reference counts)
                rng <<= 8
                if low < 0xFF000000 or low >= (1 << 32):
                    carry = low >> 32
                    temp = cache
                    while True:
                        out[pos] = (temp + carry) & 0xFF
                        pos += 1
                        temp = 0xFF
                        pending -= 1
                        if pending == 0:
                            break
                    cache = (low >> 24) & 0xFF
                pending += 1
                low = (low & 0x00FFFFFF) << 8
        cs[i] = cs[i - 1] + rec[i]
        if order >= 3 and (q != 0 or i - s0 >= _WINDOW_REBASE):
            h = min(look // 2, (i + 1) // 2)
            s0, s1, s2, s3, s4 = _after_scalars(
                order, look, i, q, s0, s1, s2, s3, s4, rec[i], rec[i - min(look, i)],
                cs[i], cs[i - h], cs[i - 2 * h] if i >= 2 * h else 0,
            )
        # _next_context, the key's modulo a mask (key * 2048 + qc >= 0: the same value, no division)
        if q != 0 and use_rep:
            rep = q
        hist = _next_hist(hist, q)
        if cm >= 2:
            key = (key * 2048 + min(max(q, -1023), 1023) + 1023) & key_mask
            hb = _hx_base(cm, key)
        q2 = q1
        q1 = q
        if pos >= limit:
            return pos
    st[0] = low
    st[1] = rng
    st[2] = cache
    st[3] = pending
    st[4] = pos
    for _ in range(5):
        _shift_low(st, out)
    return st[4]


_CHECK_SAMPLES = 128  # how often a candidate's running estimates meet the bounds (_estimate_into)
_HIST_NEXT = np.arange(3 * _N_HIST, dtype=np.int64) % _N_HIST  # hist * 3 + sign -> the next hist, no modulo
_EST_CLIP = 1023  # the estimate counts |q| <= 1023 exactly; larger q cost their Exp-Golomb length
# workspace of _estimate_into (int64, zero between calls): the first-order counts (3 x 2047), the
# magnitude counts of the coder-shaped estimate (3 x 1024), its zero-flag and sign counts (81 x 2 each)
_EST_W = 2 * _EST_CLIP + 1
_EST_MAG = 3 * _EST_W
_EST_ZERO = _EST_MAG + 3 * (_EST_CLIP + 1)
_EST_SIGN = _EST_ZERO + 2 * _N_HIST
_EST_WORDS = _EST_SIGN + 2 * _N_HIST


def x_log2_x(m: int) -> np.ndarray:
    """``c log2 c`` for ``c = 0 .. m - 1`` (0 at 0): the table :func:`_estimate_into` keeps its
    running estimates with."""
    c = np.arange(m, dtype=np.float64)
    return c * np.log2(np.maximum(c, 1.0))


def new_estimate_workspace() -> np.ndarray:
    """The zeroed counts :func:`_estimate_into` works in (it leaves them zeroed again)."""
    return np.zeros(_EST_WORDS, dtype=np.int64)


@njit(cache=True, inline="always")
def _binary_bits(c0, c1):
    """Static cost of a binary context seen c0 and c1 times: its entropy plus 1/2 log2 of its count
    (the adaptive coder's cost of learning the probability); nothing when it is certain."""
    if c0 == 0 or c1 == 0:
        return 0.0
    t = c0 + c1
    return c0 * np.log2(t / c0) + c1 * np.log2(t / c1) + 0.5 * np.log2(t)


@njit(cache=True)
def _mth_smallest(vals, count, m):
    """The ``m``-th smallest distinct value of ``vals[:count]`` (inf when there are fewer)."""
    if m <= 0 or count == 0:
        return np.inf
    v = np.sort(vals[:count])
    seen = 0
    for i in range(count):
        if i == 0 or v[i] != v[i - 1]:
            seen += 1
            if seen == m:
                return v[i]
    return np.inf


@njit(cache=True)
def _estimate_all(x, kk, cand_ai, cand_order, cand_look, ws, out, m_first, m_shaped, m_variant, prior, xlx, seg, proj):
    """Both estimates of every candidate ``j`` (apertures ``kk[cand_ai[j]]``, predictor
    ``(cand_order[j], cand_look[j])``) into ``out[j, :2]``: one compiled call per block (issue 17: the
    search's Python loop over some 50 candidates dominated blocks of a few thousand samples).

    A candidate is *dropped* (``out[j, 2] = 1``, its estimates those of the prefix it reached)
    once it cannot be among the best ``m_first`` distinct first estimates, nor the best
    ``m_variant`` of its aperture variant (0: no such rule), nor the best ``m_shaped`` distinct
    shaped estimates: its running estimates, lower bounds of its final ones
    (:func:`_first_sum`), exceed the ``m``-th best final estimates of the candidates already
    done (and of ``prior``, an (m, 2) array of an earlier call's, for the first two rules). The
    search reads only those best few, so dropping changes nothing it chooses; ``m_first = 0``
    drops nothing. Candidates likely to be good should come first (they set the bounds).
    ``xlx[c] = c log2 c`` for ``c <= n`` (:func:`x_log2_x`).

    ``seg > 0``: x (and each ``kk[a]``) is a probe of stretches of ``seg`` samples end to end
    (:func:`_stretches`), each estimated as a block of its own and the estimates summed: a closed
    loop run across a stretch's end would carry the jump between two distant parts of the block
    into its look-back, which misranks the long look-backs on smooth channels (issue 17: gimbal and
    navigation blocks of 14,000-30,000 samples, the best predictor 12th-39th on such probes,
    0th-4th on separate stretches). A sum of estimates whose running parts are lower bounds is
    bounded by the stretches done plus the running part, so the drops stay exact."""
    n = x.shape[0]
    if seg <= 0:
        seg = max(n, 1)
    rec = np.empty(max(n, 1), dtype=np.int64)
    cs = np.empty(max(n, 1), dtype=np.int64)
    nc = cand_ai.shape[0]
    np_ = prior.shape[0]
    fv = np.empty(nc + np_)
    sv = np.empty(nc + np_)
    fv[:np_] = prior[:, 0]
    sv[:np_] = prior[:, 1]
    done = np_
    vf = np.empty(nc)
    for j in range(nc):
        t_first = np.inf
        t_shaped = np.inf
        if m_first > 0:
            t_first = _mth_smallest(fv, done, m_first)
            t_shaped = _mth_smallest(sv, done, m_shaped)
            if m_variant > 0:
                cnt = 0
                for i in range(j):
                    if cand_ai[i] == cand_ai[j] and out[i, 2] == 0:
                        vf[cnt] = out[i, 0]
                        cnt += 1
                t_first = max(t_first, _mth_smallest(vf, cnt, m_variant))
        f = 0.0
        s = 0.0
        dropped = False
        for s0 in range(0, n, seg):
            s1 = min(s0 + seg, n)
            fp, sp, dropped = _estimate_into(
                x[s0:s1], kk[cand_ai[j], s0:s1], cand_order[j], cand_look[j], ws, rec, cs,
                t_first - f, t_shaped - s, xlx, proj, f, s, s0, n,
            )
            f += fp
            s += sp
            if dropped:
                break
        out[j, 0] = f
        out[j, 1] = s
        out[j, 2] = 1.0 if dropped else 0.0
        if not dropped:
            fv[done] = f
            sv[done] = s
            done += 1


@njit(cache=True)
def _first_sum(ws, qlo, qhi, learn, extra, clear):
    """The first estimate (see :func:`_estimate_into`) from the counts in ``ws`` of the q seen so
    far (``qlo <= q <= qhi``; ``learn`` = log2(n)/2 of the whole block), the counts zeroed when
    ``clear``. Each term only grows as q are counted (a context's ``N H`` = ``N log N - sum c log
    c`` grows by one count, since ``x log x`` is convex; the learning terms grow with the values
    seen), so on the q of a prefix this is a lower bound of the block's estimate (issue 17)."""
    w = _EST_W
    first = extra
    for c in range(3):
        tot = 0
        for j in range(qlo + _EST_CLIP, qhi + _EST_CLIP + 1):
            tot += ws[c * w + j]
        if tot == 0:
            continue
        lt = np.log2(tot)
        for j in range(qlo + _EST_CLIP, qhi + _EST_CLIP + 1):
            v = ws[c * w + j]
            if v > 0:
                first += v * (lt - np.log2(v)) + learn
                if clear:
                    ws[c * w + j] = 0
    return first


@njit(cache=True)
def _shaped_sum(ws, qlo, qhi, learn, extra, clear):
    """The shaped estimate, as :func:`_first_sum` the first (a lower bound on a prefix too: a
    binary context's cost grows with each count, from 0 while it is certain)."""
    shaped = extra
    for h in range(_N_HIST):
        shaped += _binary_bits(ws[_EST_ZERO + 2 * h], ws[_EST_ZERO + 2 * h + 1])
        shaped += _binary_bits(ws[_EST_SIGN + 2 * h], ws[_EST_SIGN + 2 * h + 1])
        if clear:
            ws[_EST_ZERO + 2 * h] = 0
            ws[_EST_ZERO + 2 * h + 1] = 0
            ws[_EST_SIGN + 2 * h] = 0
            ws[_EST_SIGN + 2 * h + 1] = 0
    mmax = max(-qlo, qhi)
    for c in range(3):
        base = _EST_MAG + c * (_EST_CLIP + 1)
        tot = 0
        for j in range(1, mmax + 1):
            tot += ws[base + j]
        if tot == 0:
            continue
        lt = np.log2(tot)
        for j in range(1, mmax + 1):
            v = ws[base + j]
            if v > 0:
                shaped += v * (lt - np.log2(v)) + min(learn, 2.0 * np.floor(np.log2(j)) + 1.0)
                if clear:
                    ws[base + j] = 0
    return shaped


@njit(cache=True)
def _estimate_into(x, k, order, look, ws, rec, cs, t_first, t_shaped, xlx, proj=0.0, f_before=0.0, s_before=0.0,
                   i_before=0, n_total=0):
    """Two cheap estimates, in bits, of coding x with one predictor (issue 17); nothing is coded.

    The closed loop runs exactly as in :func:`_encode_kernel` (the same predictions and q), in
    ``rec`` and ``cs`` (n each); the q are only counted, in ``ws``
    (:func:`new_estimate_workspace`, left zeroed on return).

    * ``first``: the conditional entropy of q given the sign of the previous q, plus
      ``log2(n)/2`` bits for each (context, value) seen and the Exp-Golomb length of |q| > 1023
      (the coder's bit tree learns exact magnitudes, so a lattice's large q count as symbols).
    * ``shaped``: the base coder's decisions (context mode 1, as :func:`_encode_kernel` binarizes q): the zero flag
      and the sign given the signs of the last four q, and |q| given min(|q_prev|, 2) with a new
      magnitude charged the smaller of ``log2(n)/2`` and its Exp-Golomb length. It sees the
      serial structure mode 1 learns (limit cycles, alternating corrections), which ``first``
      misses on small payloads (ZDS@8000: ``first`` ranked the best predictor 10th; this, 3rd),
      while ``first`` ranks the dense channels better where the value-history coders win (ERRP).

    Returns ``(first, shaped, dropped)``: every ``_CHECK_SAMPLES`` samples the estimates so far
    (lower bounds of the final ones) are compared with ``t_first`` and ``t_shaped``; once both
    exceed them the loop stops there and returns them with ``dropped`` true. The search codes
    the best few by each estimate.
    """
    n = x.shape[0]
    if n < 2:
        return 0.0, 0.0, False
    w = _EST_W
    rec[0] = x[0]
    cs[0] = x[0]
    s0, s1, s2, s3, s4 = _ramp_start(x[0], order)
    lsh = _log2_exact(look)
    ctx = 0
    hist = 0
    a1 = 0
    extra = 0.0
    qlo = 0
    qhi = 0
    # Every _CHECK_SAMPLES q, lower bounds of the final estimates (see _first_sum) are held
    # against t_first and t_shaped; both above: the candidate is dropped (issue 17). They are kept
    # as q are counted, from ``xlx[c] = c log2 c`` (a context's N H = xlx[N] - the sum of xlx[c]
    # over its values): the first estimate of the q so far, and the shaped one's magnitude part
    # (its binary contexts, >= 0, left out: keeping them cost more than they dropped).
    track = t_first < np.inf and t_shaped < np.inf
    check = _CHECK_SAMPLES if track else n
    learn = 0.5 * np.log2(n)
    seen_first = 0.0  # learn for each (context, value) seen
    seen_shaped = 0.0  # the new-magnitude charges
    s_first = 0.0  # sum of xlx[count] over the first estimate's (context, value) counts
    s_mag = 0.0  # the same over the shaped estimate's magnitude counts
    n_ctx = np.zeros(3, dtype=np.int64)  # q counted per context of the first estimate
    n_mag = np.zeros(3, dtype=np.int64)  # magnitudes counted per context of the shaped one
    for i in range(1, n):
        if i == check:
            # (the margin covers the float rounding of the final sums)
            lb_first = extra + seen_first + xlx[n_ctx[0]] + xlx[n_ctx[1]] + xlx[n_ctx[2]] - s_first
            lb_shaped = extra + seen_shaped + xlx[n_mag[0]] + xlx[n_mag[1]] + xlx[n_mag[2]] - s_mag
            drop = lb_first > t_first * (1 + 1e-9) + 1e-6 and lb_shaped > t_shaped * (1 + 1e-9) + 1e-6
            if proj > 0 and not drop and _SCREEN_FROM * (i_before + i) >= n_total:
                # the screen (heuristic): both estimates so far, their entropy parts projected to
                # the whole probe or block (the learning charges are paid up front, not per
                # sample), ``proj`` times the bounds or more
                frac = n_total / (i_before + i)
                drop = ((f_before + lb_first - seen_first) * frac + seen_first > (t_first + f_before) * proj
                        and (s_before + lb_shaped - seen_shaped) * frac + seen_shaped > (t_shaped + s_before) * proj)
            if drop:
                pf = _first_sum(ws, qlo, qhi, learn, extra, True)
                return pf, _shaped_sum(ws, qlo, qhi, learn, extra, True), True
            check += _CHECK_SAMPLES
        p = _predict(
            rec[i - 1], rec[max(i - 1 - look, 0)], rec[max(i - 1 - 2 * look, 0)] if order == 2 else 0,
            rec[s0], s0, s1, s2, s3, s4, i, order, look, lsh,
        )
        s = 2 * k[i] + 1
        d = x[i] - p + k[i]
        q = 0 if 0 <= d < s else d // s  # most q are 0: no division for them
        rec[i] = p + q * s
        if order == 4:  # only the window fit reads the running sums
            cs[i] = cs[i - 1] + rec[i]
        if order >= 3 and (q != 0 or i - s0 >= _WINDOW_REBASE):
            h = min(look // 2, (i + 1) // 2)
            if order == 4:
                s0, s1, s2, s3, s4 = _after_scalars(
                    order, look, i, q, s0, s1, s2, s3, s4, rec[i], 0,
                    cs[i], cs[i - h], cs[i - 2 * h] if i >= 2 * h else 0,
                )
            else:
                s0, s1, s2, s3, s4 = _after_scalars(
                    order, look, i, q, s0, s1, s2, s3, s4, rec[i], rec[i - min(look, i)], 0, 0, 0,
                )
        qc = min(max(q, -_EST_CLIP), _EST_CLIP)
        b = ctx * w + qc + _EST_CLIP
        v = ws[b]
        ws[b] = v + 1
        if v == 0:
            seen_first += learn
        qlo = min(qlo, qc)
        qhi = max(qhi, qc)
        if track:
            s_first += xlx[v + 1] - xlx[v]
            n_ctx[ctx] += 1
        if q == 0:
            ws[_EST_ZERO + 2 * hist] += 1
            hist = _HIST_NEXT[hist * 3]
            ctx = 0
        else:
            extra_q = 0.0
            if qc != q:
                extra_q = 2.0 * np.log2(abs(q)) + 1.0
            extra += extra_q
            ws[_EST_ZERO + 2 * hist + 1] += 1
            mag = abs(qc)
            b = _EST_MAG + min(a1, 2) * (_EST_CLIP + 1) + mag
            v = ws[b]
            ws[b] = v + 1
            if v == 0:
                seen_shaped += min(learn, 2.0 * np.floor(np.log2(mag)) + 1.0)
            if track:
                s_mag += xlx[v + 1] - xlx[v]
                n_mag[min(a1, 2)] += 1
            if q > 0:
                ws[_EST_SIGN + 2 * hist] += 1
                hist = _HIST_NEXT[hist * 3 + 1]
                ctx = 1
            else:
                ws[_EST_SIGN + 2 * hist + 1] += 1
                hist = _HIST_NEXT[hist * 3 + 2]
                ctx = 2
        a1 = abs(q)
    first = _first_sum(ws, qlo, qhi, learn, extra, True)
    return first, _shaped_sum(ws, qlo, qhi, learn, extra, True), False


@njit(cache=True)
def _decode_kernel(n, x0, k, order, look, coder, buf):
    """Inverse of :func:`_encode_kernel`: the reconstruction at every tick."""
    rec = np.empty(n, dtype=np.int64)
    if n == 0:
        return rec
    use_rep, cm, sh = _coder_switches(coder)
    rec[0] = x0
    P = _new_model(cm)
    st = np.array([_MASK32, 0, 0], dtype=np.int64)
    for _ in range(5):
        b = buf[st[2]] if st[2] < buf.shape[0] else 0
        st[2] += 1
        st[1] = ((st[1] << 8) | b) & _MASK32
    pst, cs = _loop_start(rec, n, order)
    lsh = _log2_exact(look)
    q1 = 0
    q2 = 0
    rep = 0
    hist = 0
    key = 0
    for i in range(1, n):
        q = _dec_symbol(st, buf, P, sh, cm, q1, q2, rep, hist, key)
        p = _predict(
            rec[i - 1], rec[max(i - 1 - look, 0)], rec[max(i - 1 - 2 * look, 0)], rec[pst[0]],
            pst[0], pst[1], pst[2], pst[3], pst[4], i, order, look, lsh,
        )
        rec[i] = p + q * (2 * k[i] + 1)
        cs[i] = cs[i - 1] + rec[i]
        if order >= 3 and (q != 0 or i - pst[0] >= _WINDOW_REBASE):  # the call alone costs (see _after_scalars)
            _after(rec, i, order, look, pst, q, cs)
        q1, q2, rep, hist, key = _next_context(q, q1, rep, hist, key, use_rep, cm)
    return rec


# ---- public API ---------------------------------------------------------------------------


@dataclass(frozen=True, slots=True, kw_only=True)
class DpcmCompressed:
    """One block coded with the modern codec.

    Attributes
    ----------
    n_samples : int
        Original samples in the block.
    first_lsb : int
        x_0, sent exactly in the header.
    predictor : int
        Index of the predictor in :data:`PREDICTORS`.
    coder : int
        The entropy coder's switches, chosen per block by trial and stored as the header's
        ``flags``: bit 0 codes the "q repeats the last non-zero q (or its negative)" flags (they
        pay on pulses and repeated steps, cost on dense residuals), bits 1-2 the context mode
        (0: magnitudes of the two previous q; 1: signs of the last four q), bits 3-4 the
        adaptation rates (index into :data:`RATES`).
    aperture_changes : numpy.ndarray
        ``(m, 2)`` int64 rows ``(tick, K)``: the aperture from that tick on (first row at tick 0).
    payload : bytes
        The range-coder output.
    t_first_s, period_s : float
        Time of tick 0 (s from GRR) and tick period (s).
    """

    n_samples: int
    first_lsb: int
    predictor: int
    coder: int
    aperture_changes: np.ndarray
    payload: bytes
    t_first_s: float = 0.0
    period_s: float = 1.0

    @property
    def repeat_flags(self) -> bool:
        """Whether the repeat flags are coded (bit 0 of :attr:`coder`)."""
        return bool(self.coder & 1)

    @property
    def n_words(self) -> int:
        """26-bit words of the packed block (header included), as :func:`pack_dpcm` emits."""
        payload_words = -(-8 * len(self.payload) // DATA_FIELD_BITS)
        return N_HEADER_WORDS + 1 + 2 * int(self.aperture_changes.shape[0]) + 1 + payload_words


class _Workspaces(threading.local):
    """One model workspace, estimate workspace and generation counter per thread, kept between
    blocks (issue 17: a fresh 10 MB workspace per block cost page faults on every block; the
    generation stamps make reuse exact, and a thread of its own keeps concurrent encoders apart)."""

    def __init__(self) -> None:
        self.P: np.ndarray | None = None
        self.est = new_estimate_workspace()
        self.xlx = x_log2_x(1 << 16)
        self.gen = 0


_WORKSPACES = _Workspaces()
_NO_LIMIT = 1 << 62


class _Trials:
    """The encoder's trials of one block: one output buffer and one model workspace for all of
    them, each trial with a new generation (:func:`new_workspace`), so a trial costs its samples only."""

    def __init__(self, n: int) -> None:
        # Worst case per sample: <= 71 binary decisions (zero, 2 repeat flags, sign, 34 unary, 33
        # mantissa), each at probability >= _PROB_MIN/32768 (<= 9 bits): < 80 bytes. The buffer
        # never overflows.
        self.out = np.empty(n * 96 + 64, dtype=np.uint8)
        ws = _WORKSPACES
        if ws.P is None:
            ws.P = new_workspace()
        self.P = ws.P
        self._ws = ws

    def code(self, x: np.ndarray, k: np.ndarray, order: int, look: int, coder: int, limit: int = _NO_LIMIT) -> int:
        """Bytes of x coded with one predictor and coder (the payload left in ``out``); a trial
        that reaches ``limit`` bytes stops and returns a count >= ``limit`` (no payload)."""
        self._ws.gen += 1
        return int(_encode_kernel(x, k, order, look, coder, self.out, self.P, self._ws.gen, limit))

    def estimates(self, x: np.ndarray, kk: np.ndarray, cands, reads=(0, 0, 0), prior=(), seg: int = 0,
                  proj: float = 0.0) -> list[tuple[float, float, int, int]]:
        """``(first, shaped, variant, predictor)`` of every ``(variant, predictor)`` in ``cands``,
        the apertures of variant ``a`` in ``kk[a]``, in one compiled call (:func:`_estimate_all`).

        ``reads = (m_first, m_shaped, m_variant)``: only the candidates that can be among the best
        ``m_first`` distinct first estimates (with ``prior``, earlier ``(first, shaped, ...)``
        results, counted), the best ``m_variant`` of their variant or the best ``m_shaped``
        distinct shaped estimates are returned; the others are dropped part-way (issue 17).
        The candidates are estimated in :data:`_ESTIMATE_ORDER`, likely winners first. ``seg > 0``:
        x is a probe of stretches of ``seg`` samples, each estimated on its own."""
        if not cands:
            return []
        cands = sorted(cands, key=lambda c: (_ESTIMATE_RANK[c[1]], c[0]))
        ai = np.array([a for a, _ in cands], dtype=np.int64)
        pred = np.array([PREDICTORS[p] for _, p in cands], dtype=np.int64)
        out = np.empty((len(cands), 3), dtype=np.float64)
        pr = np.array([r[:2] for r in prior], dtype=np.float64).reshape(-1, 2)
        if self._ws.xlx.shape[0] <= x.shape[0]:
            self._ws.xlx = x_log2_x(2 * x.shape[0])
        _estimate_all(x, kk, ai, pred[:, 0].copy(), pred[:, 1].copy(), self._ws.est, out, *reads, pr, self._ws.xlx, seg, proj)
        return [(float(f), float(s), a, p) for (f, s, dropped), (a, p) in zip(out.tolist(), cands) if not dropped]


def _aperture_changes(k: np.ndarray) -> np.ndarray:
    if k.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    if k.min() == k.max():  # a constant aperture, the usual block: one pair, no diff of the block
        return np.array([[0, k[0]]], dtype=np.int64)
    at = np.flatnonzero(np.diff(k, prepend=k[0] - 1) != 0)
    return np.stack([at, k[at]], axis=1).astype(np.int64)


def _expand_aperture(changes: np.ndarray, n: int) -> np.ndarray:
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    counts = np.diff(np.append(changes[:, 0], n))
    return np.repeat(changes[:, 1], counts).astype(np.int64)


@njit(cache=True)
def _common_steps(x, m):
    """The ``m`` most common non-zero steps ``|x[i+1] - x[i]|``, the most common first, ties to the
    smaller step (as ``np.unique`` then a stable sort by count would give them), in one compiled
    pass (issue 17: the NumPy version's temporaries cost ~3 % of a short block's search)."""
    n = x.shape[0]
    d = np.empty(max(n - 1, 0), dtype=np.int64)
    cnt = 0
    dmax = 0
    for i in range(n - 1):
        v = abs(x[i + 1] - x[i])
        if v > 0:
            d[cnt] = v
            cnt += 1
            dmax = max(dmax, v)
    if dmax < 4 * cnt + 1024:  # a table of counts by step, no sort
        counts = np.zeros(dmax + 1, dtype=np.int64)
        for i in range(cnt):
            counts[d[i]] += 1
        vals = np.arange(dmax + 1)
    else:
        ds = np.sort(d[:cnt])
        vals = np.empty(cnt, dtype=np.int64)
        counts = np.zeros(cnt, dtype=np.int64)
        u = -1
        for i in range(cnt):
            if u < 0 or ds[i] != vals[u]:
                u += 1
                vals[u] = ds[i]
            counts[u] += 1
        vals = vals[: u + 1]
        counts = counts[: u + 1]
    top = np.empty(m, dtype=np.int64)
    found = 0
    for j in range(m):
        best = 0
        at = -1
        for i in range(counts.shape[0]):
            if counts[i] > best:  # strictly: the first (smallest) step of the largest count
                best = counts[i]
                at = i
        if at < 0:
            break
        top[found] = vals[at]
        found += 1
        counts[at] = 0
    return top[:found]


def _effective_apertures(x: np.ndarray, k: np.ndarray) -> list[np.ndarray]:
    """Apertures to try: the given one, and smaller ones whose step 2K'+1 divides a common step.

    A smaller aperture never breaks the bound. On lattice-valued channels (a resolver count of
    ~520 LSB, accelerometer pulses) a quantizer step that divides the lattice spacing keeps the
    closed loop's reconstruction error from wandering between two quantizer cells, which can save
    more bits than the wider aperture does (fixture THETY: 1.9 bits at K' = 2, 2.5 at K = 4).
    The aperture actually used is recorded in the block, so the receiver needs nothing else.
    """
    out = [k]
    if k.size < 2 or k.max() == 0:
        return out
    kmax = int(k.max())
    seen = set()
    for g in _common_steps(x, 3):
        for kk in range(min(kmax - 1, _MAX_ALIGNED_APERTURE_LSB), 0, -1):
            if int(g) % (2 * kk + 1) == 0:
                if kk not in seen and len(seen) < 2:
                    seen.add(kk)
                    out.append(np.minimum(k, kk))
                break
    return out


def _best_predictor(
    x: np.ndarray, k: np.ndarray, predictors, enc: _Trials, coders=(_BASE_CODER, _BASE_CODER | 1)
) -> tuple[int, int, int]:
    """(bytes, predictor index, coder) of the cheapest coding of x at apertures k, over ``coders``."""
    n = x.shape[0]
    if len(predictors) > N_FULL_TRIALS and n > 3 * _PROBE_SAMPLES:
        # Choose by coding three probe stretches (start, middle, end) with every predictor, then
        # code the whole block with the best few: ~4x cheaper than trying all (the chosen
        # predictor is recorded, so decoding never guesses). The probes use the cheapest coder
        # (context mode 0, no repeat flags).
        starts = (0, (n - _PROBE_SAMPLES) // 2, n - _PROBE_SAMPLES)
        probe = []
        for pi in predictors:
            order, look = PREDICTORS[pi]
            probe.append(sum(enc.code(x[s0 : s0 + _PROBE_SAMPLES], k[s0 : s0 + _PROBE_SAMPLES],
                                            order, look, 0) for s0 in starts))
        predictors = tuple(predictors[j] for j in np.argsort(probe, kind="stable")[:N_FULL_TRIALS])
    best = (-1, 0, 0)
    for pi in predictors:
        order, look = PREDICTORS[pi]
        for coder in coders:
            nb = enc.code(x, k, order, look, coder)
            if best[0] < 0 or nb < best[0]:
                best = (nb, int(pi), coder)
    return best


def _stretches(a: np.ndarray, size: int) -> np.ndarray:
    """Three stretches of ``size`` samples (start, middle, end) end to end: a probe of the block."""
    n = a.shape[0]
    return np.ascontiguousarray(np.concatenate([a[s0 : s0 + size] for s0 in (0, (n - size) // 2, n - size)]))


def _by_first(ranked):
    """(first, shaped, variant, predictor) tuples by the first-order estimate; ties to the given
    aperture, then the earlier predictor."""
    return sorted(ranked, key=lambda r: (r[0], r[2], r[3]))


def _by_shaped(ranked):
    """The same by the coder-shaped estimate."""
    return sorted(ranked, key=lambda r: (r[1], r[2], r[3]))


def _distinct(ranked, count: int) -> list[tuple[int, int]]:
    """The first ``count`` (variant, predictor) pairs of ``ranked`` with distinct estimates."""
    out: list[tuple[int, int]] = []
    seen: set[tuple[float, float]] = set()
    for f, s, ai, pi in ranked:
        if len(out) == count:
            break
        if (f, s) not in seen:
            seen.add((f, s))
            out.append((ai, pi))
    return out


def _code_by_estimate(x: np.ndarray, k: np.ndarray, predictors, enc: _Trials) -> tuple[int, int, int, np.ndarray]:
    """(bytes, predictor, coder, apertures) of a block, its payload left in ``enc.out[:bytes]``.

    Issue 17: the whole-block search coded a block about 245 times (THETX, 20,300 samples) and a
    long block whole about 29 times, which made dpcm 150x slower than SZ3. Here every
    (aperture variant, predictor) pair is ranked by the two estimates of
    :func:`_estimate_all` (the closed loop without the coder), on the whole block up to
    ``_ESTIMATE_WHOLE_SAMPLES``, else on three stretches of ``_PROBE_SAMPLES`` (start, middle,
    end) with the best re-estimated whole; the best few by each estimate are coded.
    docs/compression.md section 3, "Search by estimate", gives each step and the channel that
    asked for it; ``bench/bench_dpcm.py`` measures the bytes of every block against
    ``search="whole"``.
    """
    n = x.shape[0]
    long_block = n > LONG_BLOCK_SAMPLES
    variants = _effective_apertures(x, k)
    probed = n > _ESTIMATE_WHOLE_SAMPLES
    xs = _stretches(x, _PROBE_SAMPLES) if probed else x
    kk = np.stack(variants)
    kks = np.stack([_stretches(v, _PROBE_SAMPLES) for v in variants]) if probed else kk
    preds = [int(pi) for pi in predictors]
    if _SLOPE_1 in preds and _RAMP_1 in preds:
        # the ramp (3, 1) is the slope (1, 1) under another name, and the earlier index wins ties
        preds.remove(_RAMP_1)
    # (first, shaped, aperture variant, predictor): every predictor at the given aperture; the
    # reduced apertures its best few by each estimate, then the others, dropped unless they are
    # the best by either estimate (on a probe: among the best few, as the probe's later steps
    # read; scan seed 23 block 166, the best 3rd there), or by the screen (on a wrapped ramp the
    # aligned aperture changes the ranking: bench_dpcm.py --scan, 849 bytes against 359 with the
    # best few only)
    # Only the best few by each estimate are read below, so the others are dropped part-way, as
    # soon as their running estimates (lower bounds) pass the best few's (exact: the same choices;
    # issue 17): ``reads`` is how many each step reads. The reduced apertures' candidates count
    # the given aperture's as well; the last step before coding reads only the finalists.
    if long_block:
        reads = (N_PROBES_CODED, max(N_SHAPED_PROBES, N_PER_APERTURE), 0)
    elif probed:
        reads = (max(N_REESTIMATED, N_PER_APERTURE), max(N_SHAPED_STRETCHES, N_PER_APERTURE), N_PER_VARIANT)
    else:
        reads = (N_PER_APERTURE, max(N_PER_APERTURE, N_SHAPED_SMALL), 0)
    final_reads = (1, N_SHAPED_SMALL, 0)

    def rank(xe, kke, seg=0):
        ranked = enc.estimates(xe, kke, [(0, pi) for pi in preds], reads, seg=seg)
        if len(variants) > 1:
            top = {r[3] for r in _by_first(ranked)[:N_PER_APERTURE]} | {r[3] for r in _by_shaped(ranked)[:N_PER_APERTURE]}
            ranked += enc.estimates(xe, kke, [(ai, pi) for ai in range(1, len(variants)) for pi in preds if pi in top],
                                    final_reads if not probed else reads, ranked, seg)
            ranked += enc.estimates(xe, kke, [(ai, pi) for ai in range(1, len(variants)) for pi in preds if pi not in top],
                                    reads[:2] + (0,) if probed else (1, 1, 0), ranked, seg, _SCREEN_PROJECTED)
        return ranked

    if not probed:
        ranked = rank(x, kk)
    elif long_block:
        ranked = rank(xs, kks)
    else:
        # Ranked on the probe's stretches each on its own: a closed loop run across a stretch's
        # end carries the jump between two distant parts of the block into its look-back, which
        # misranks the long look-backs of smooth channels (issue 17: gimbal and navigation blocks
        # of 14,000-30,000 samples of bench_dpcm.py --scan, the best predictor 12th-39th on the
        # probe as one block, 0th-4th on its stretches). Where the stretches hold almost no change
        # (a sparse channel: CHIZ@2000, every predictor's estimates equal) they rank nothing, and
        # the probe is ranked as one block (its jumps tell the predictors apart).
        ranked = rank(xs, kks, _PROBE_SAMPLES)
        best = min((f, s) for f, s, _, _ in ranked)
        if sum((f, s) == best for f, s, _, _ in ranked) > _MAX_TIED:
            ranked = rank(xs, kks)
    if probed and not long_block:
        # the probes' best few by the first estimate (each variant's best two among them) and the
        # best few by the shaped one, re-estimated on the whole block
        first = _by_first(ranked)
        keep = _distinct(first, N_REESTIMATED)
        for ai in range(len(variants)):
            keep += [p for p in _distinct([r for r in first if r[2] == ai], N_PER_VARIANT) if p not in keep]
        keep += [p for p in _distinct(_by_shaped(ranked), N_SHAPED_STRETCHES) if p not in keep]
        ranked = enc.estimates(x, kk, keep, final_reads)
    if long_block:
        return _code_long(x, variants, kk, ranked, xs, enc)
    # Coded with the base coder: the best by the first estimate and the best few by the shaped one
    # (more where the payload is small: coding is cheap there and the estimates err most, CHIZ,
    # ZDS; on a dense channel the two estimates mostly agree on the best, coded once). Equal
    # estimates are, in practice, one predictor under two names: counted and coded once.
    small = min(r[1] for r in ranked) < 8 * SMALL_PAYLOAD_BYTES
    est = {(ai, pi): (f, s) for f, s, ai, pi in ranked}
    finalists = _distinct(_by_first(ranked), 1)
    for pair in _distinct(_by_shaped(ranked), N_SHAPED_SMALL if small else N_SHAPED):
        if est[pair] not in {est[p] for p in finalists}:
            finalists.append(pair)
    base: list[tuple[int, int, int]] = []  # (bytes, order of coding, finalist)
    best: tuple[int, int, int, np.ndarray] | None = None
    kept = np.empty(0, dtype=np.uint8)
    for j, (ai, pi) in enumerate(finalists):
        # the finalists compete with the repeat flags off; the winner then tries them on
        nb = enc.code(x, variants[ai], *PREDICTORS[pi], _BASE_CODER, best[0] + 2 if best else _NO_LIMIT)
        base.append((nb, j, j))
        if best is None or nb < best[0]:
            best = (nb, pi, _BASE_CODER, variants[ai])
            kept = enc.out[:nb].copy()
    assert best is not None
    # the winner tries the other coders; on a small payload, so does every finalist within a byte
    # of it (XDM@2000: two apertures tie at 21 bytes and only the second reaches 20 with mode 2)
    b0 = min(base)[0]
    tries = [j for nb, _, j in sorted(base) if nb == b0 or (small and nb <= b0 + 1)]
    for j in tries:
        ai, pi = finalists[j]
        k_eff = variants[ai]
        order, look = PREDICTORS[pi]
        top = _BASE_CODER
        top_nb = base[j][0]
        passed = None
        if probed:
            # on the probes first: a coder is coded whole only if its probe is within
            # _CODER_SCREEN_MARGIN of the base coder's (the probes overstate the value-history
            # modes' cost by up to ~15 %: they learn slowly; ERRP@2000 wins 10 % with mode 3
            # whole at 1.04 on the probes, while THETX's 1.25-1.27 lose whole too)
            cap = (1 + _CODER_SCREEN_MARGIN) * enc.code(xs, kks[ai], order, look, _BASE_CODER)
            # mode 2 with the repeat flags is screened only where the flags or mode 2 alone pass
            # (on every fixture block it passes only there; issue 17: a probe coding saved on the
            # dense channels, where all three fail)
            passed = {c for c in (_BASE_CODER | 1, _ALT_CODERS[0])
                      if enc.code(xs, kks[ai], order, look, c, int(cap) + 1) < cap}
            if passed and enc.code(xs, kks[ai], order, look, _ALT_CODERS[1], int(cap) + 1) < cap:
                passed.add(_ALT_CODERS[1])
        for coder in (_BASE_CODER | 1, *_ALT_CODERS):
            if coder == _ALT_CODERS[2] and top not in _ALT_CODERS[:2] and not small and not (
                passed and _ALT_CODERS[0] in passed
                and enc.code(xs, kks[ai], order, look, coder, int(cap) + 1) < cap
            ):
                # three-value histories (mode 3) only where two-value ones (mode 2) paid, except on a
                # small payload (coding is cheap there: scan blocks of 2,000 samples won 3 % by mode 3
                # where mode 2 lost) or where mode 2 passed the probe and mode 3 does too (a wrapped
                # ramp of the scan: mode 2 lost whole, mode 3 won 31 %)
                break
            if passed is not None and coder in _ALT_CODERS[:2] + (_BASE_CODER | 1,) and coder not in passed:
                continue
            nb = enc.code(x, k_eff, order, look, coder, best[0])
            if nb < top_nb:
                top, top_nb = coder, nb
            if nb < best[0]:
                best = (nb, pi, coder, k_eff)
                kept = enc.out[:nb].copy()
    if best[2] != _BASE_CODER and best[0] < (1 - _CODER_REORDERS) * b0:
        # a coder that saves this much can reorder the finalists (wrapped ramps of the scan: with
        # mode 2/3 another aperture wins by 17-40 %), so the others try it too
        for j, (ai, pi) in enumerate(finalists):
            if j in tries:
                continue
            nb = enc.code(x, variants[ai], *PREDICTORS[pi], best[2], best[0])
            if nb < best[0]:
                best = (nb, pi, best[2], variants[ai])
                kept = enc.out[:nb].copy()
    enc.out[: best[0]] = kept
    return best


def _code_long(x, variants, kk, ranked, xs, enc: _Trials) -> tuple[int, int, int, np.ndarray]:
    """:func:`_code_by_estimate` for a block longer than ``LONG_BLOCK_SAMPLES``: ``ranked`` holds
    the probes' estimates; the best few are re-ranked by coding the probes, one or two coded whole."""
    # the estimate misranks the window-fit ramps on short probes: the best few by estimate are
    # re-ranked by coding the probes
    by_first = [(ai, pi) for _, _, ai, pi in _by_first(ranked)]
    # Only the N_FINALISTS best distinct probe costs are read below, so each probe is coded with
    # the limit of the second best distinct cost so far, plus one: a trial that reaches it is
    # strictly behind two others and can be stopped (exact; issue 17: the losers' probes were
    # coded to their end)
    coded_probes = []
    best_two: list[int] = []
    for ai, pi in by_first[:N_PROBES_CODED]:
        limit = best_two[N_FINALISTS - 1] + 1 if len(best_two) >= N_FINALISTS else _NO_LIMIT
        nb = enc.code(xs, _stretches(variants[ai], _PROBE_SAMPLES), *PREDICTORS[pi], 0, limit)
        coded_probes.append((nb, ai, pi))
        if nb < limit and nb not in best_two:
            best_two = sorted(best_two + [nb])[:N_FINALISTS]
    coded_probes.sort()
    finalists: list[tuple[float, int, int]] = []
    seen: set[float] = set()
    per_variant = [0] * len(variants)
    for est, ai, pi in coded_probes:
        # equal costs are, in practice, the same predictor under two names; the estimate misjudges
        # how much an aligned aperture saves, so each variant keeps its best few
        if est not in seen and (len(finalists) < N_FINALISTS or per_variant[ai] < N_PER_VARIANT):
            seen.add(est)
            finalists.append((est, ai, pi))
            per_variant[ai] += 1
    finalists = sorted((f, ai, pi) for f, _, ai, pi in enc.estimates(x, kk, [(ai, pi) for _, ai, pi in finalists[:N_FINALISTS]]))
    # on a small payload (coding whole is cheap there) the best by the shaped estimate competes too
    # (CHIZ@8000: the first estimate put the best predictor 13th); the probes of a sparse channel
    # may hold no change at all, so the shaped estimate's best few are re-estimated whole
    to_code = [(ai, pi) for est, ai, pi in finalists if est <= (1 + _NEAR_TIE) * finalists[0][0]]
    screened = set(to_code)  # may be dropped on the short probe; the shaped estimate's pick below not
    by_shaped = _by_shaped(ranked)
    if by_shaped[0][1] * x.shape[0] / xs.shape[0] < 8 * SMALL_PAYLOAD_BYTES:
        whole = min((s, ai, pi) for _, s, ai, pi in enc.estimates(x, kk, _distinct(by_shaped, N_SHAPED_PROBES)))
        if whole[1:] not in to_code:
            to_code.append(whole[1:])
    coded: list[tuple[int, int, int, int, np.ndarray]] = []  # (bytes, alt probe, predictor, coder, apertures)
    kept = np.empty(0, dtype=np.uint8)
    xl = _stretches(x, _CODER_PROBE_SAMPLES)
    short_probe = {(ai, pi): nb for nb, ai, pi in coded_probes}
    leader = None
    for ai, pi in to_code:
        if leader is not None and (ai, pi) in screened and leader in short_probe and (
            short_probe[ai, pi] > (1 + _CODER_SCREEN_MARGIN) * short_probe[leader]
        ):
            # clearly behind the leader on the short probe already coded (THETX@8000, ERRY@8000:
            # +20 %): the longer coder probe would drop it too (issue 17: 0.6 n of codings saved);
            # not the shaped estimate's pick of a small payload, whose probes may hold no change
            # (CHIZ@8000)
            continue
        order, look = PREDICTORS[pi]
        kl = _stretches(variants[ai], _CODER_PROBE_SAMPLES)
        probe = {_BASE_CODER: enc.code(xl, kl, order, look, _BASE_CODER)}
        # the repeat flags win the probe only below the base coder's bytes (ties: the base coder)
        probe[_BASE_CODER | 1] = enc.code(xl, kl, order, look, _BASE_CODER | 1, probe[_BASE_CODER])
        base = min((_BASE_CODER, _BASE_CODER | 1), key=lambda c: probe[c])
        if coded and probe[base] > (1 + _CODER_SCREEN_MARGIN) * coded[0][1]:
            continue  # clearly behind the leader on the probe too (THETX@8000: +21 %): not coded whole
        nb = enc.code(x, variants[ai], order, look, base, coded[0][0] if coded else _NO_LIMIT)
        if not coded or nb < coded[0][0]:
            kept = enc.out[:nb].copy()
            coded.insert(0, (nb, probe[base], pi, base, variants[ai]))
            leader = (ai, pi)
    nb, probe_base, pi, base, k_used = coded[0]
    order, look = PREDICTORS[pi]
    kl = _stretches(k_used, _CODER_PROBE_SAMPLES)
    # an alternative coder is coded whole only if its probe beats the base coder's; three-value
    # histories (mode 3) are probed only where two-value ones (mode 2) beat it, as on short blocks
    # Mode 2 is first screened on the short probe (the estimate's stretches, a third of the longer
    # one), within _CODER_SCREEN_MARGIN of the base coder there as on shorter blocks: on a channel
    # where it loses by far (THETX, ERRY @8000) that saves its two longer probes (issue 17)
    ks = _stretches(k_used, _PROBE_SAMPLES)
    cap = (1 + _CODER_SCREEN_MARGIN) * enc.code(xs, ks, order, look, base)
    screened = [c for c in _ALT_CODERS[:2] if enc.code(xs, ks, order, look, c, int(cap) + 1) < cap]
    probe = {c: enc.code(xl, kl, order, look, c, probe_base) for c in screened}
    if probe and min(probe.values()) < probe_base:
        probe.update({c: enc.code(xl, kl, order, look, c, probe_base) for c in _ALT_CODERS[2:]})
    alt = min(probe, key=lambda c: (probe[c], _ALT_CODERS.index(c))) if probe else base
    if probe and probe[alt] < probe_base:
        nb_alt = enc.code(x, k_used, order, look, alt, nb)
        if nb_alt < nb:
            return nb_alt, pi, alt, k_used
    enc.out[:nb] = kept
    return nb, pi, base, k_used


def dpcm_encode(
    samples_lsb,
    aperture_lsb,
    *,
    t_first_s: float = 0.0,
    period_s: float = 1.0,
    predictors: tuple[int, ...] | None = None,
    search: str = "auto",
) -> DpcmCompressed:
    """Encode one uniformly sampled block with the modern codec.

    Parameters
    ----------
    samples_lsb : array_like of int
        The quantity at its source rate, LSB.
    aperture_lsb : int or array_like of int
        Error bound K in LSB (scalar or per sample). ``0`` is lossless.
    t_first_s, period_s : float
        Time of the first sample (s from GRR) and the sample period (s).
    predictors : tuple of int, optional
        Indices into :data:`PREDICTORS` to try (default: all); the one giving the fewest bytes
        wins (ties: the first listed).
    search : {"auto", "whole"}
        How predictor, aperture and coder are chosen. ``"auto"``: candidates are ranked by a
        first-order estimate of their bits and only the best few coded
        (:func:`_code_by_estimate`, issue 17: bits within 1 % of ``"whole"`` on the benchmarks);
        ``"whole"``: every trial codes the whole block (the search before issue 17).

    Returns
    -------
    DpcmCompressed
        Every sample reconstructs within its K (:func:`dpcm_reconstruct`).

    Raises
    ------
    CompressionError
        On bad samples, apertures, period, predictor list or search.
    """
    if search not in ("auto", "whole"):
        raise CompressionError(f"search must be 'auto' or 'whole', found {search!r}")
    x = as_samples(samples_lsb)
    k = as_aperture_array(aperture_lsb, x.shape[0])
    if not (np.isfinite(period_s) and period_s > 0):
        raise CompressionError(f"period_s must be a positive finite number, found {period_s}")
    if predictors is None:
        predictors = tuple(range(len(PREDICTORS)))
    if not predictors or any(
        (not isinstance(p, (int, np.integer))) or not 0 <= p < len(PREDICTORS) for p in predictors
    ):
        raise CompressionError(
            f"predictors must be indices 0..{len(PREDICTORS) - 1} into PREDICTORS, found {predictors!r}"
        )
    n = x.shape[0]
    enc = _Trials(n)
    if search == "auto" and n > 1:
        nb, pi, coder, k_used = _code_by_estimate(x, k, predictors, enc)
        return DpcmCompressed(
            n_samples=int(n), first_lsb=int(x[0]), predictor=pi, coder=coder,
            aperture_changes=_aperture_changes(k_used), payload=enc.out[:nb].tobytes(),
            t_first_s=float(t_first_s), period_s=float(period_s),
        )
    best: tuple[int, int, int, np.ndarray] | None = None
    for k_eff in _effective_apertures(x, k):
        nb, pi, coder = _best_predictor(x, k_eff, predictors, enc, (_BASE_CODER, _BASE_CODER | 1))
        if best is None or nb < best[0]:
            best = (nb, pi, coder, k_eff)
    assert best is not None
    # then the value-history context modes, with the winner's predictor and aperture
    order, look = PREDICTORS[best[1]]
    for coder in _ALT_CODERS:
        nb = enc.code(x, best[3], order, look, coder)
        if nb < best[0]:
            best = (nb, best[1], coder, best[3])
    order, look = PREDICTORS[best[1]]
    nb = enc.code(x, best[3], order, look, best[2])
    best_bytes = enc.out[:nb].tobytes()
    return DpcmCompressed(
        n_samples=int(n),
        first_lsb=int(x[0]) if n else 0,
        predictor=best[1],
        coder=best[2],
        aperture_changes=_aperture_changes(best[3]),
        payload=best_bytes,
        t_first_s=float(t_first_s),
        period_s=float(period_s),
    )


def dpcm_reconstruct(compressed: DpcmCompressed) -> np.ndarray:
    """Receiver-side reconstruction at every tick (float64, LSB; integer-valued)."""
    c = compressed
    k = _expand_aperture(c.aperture_changes, c.n_samples)
    buf = np.frombuffer(c.payload, dtype=np.uint8)
    order, look = PREDICTORS[c.predictor]
    return _decode_kernel(c.n_samples, c.first_lsb, k, order, look, c.coder, buf).astype(np.float64)


def pack_dpcm(compressed: DpcmCompressed, id_code: int) -> np.ndarray:
    """Lay out a modern-codec block as 26-bit data words (uint32), header first."""
    c = compressed
    payload = np.frombuffer(c.payload, dtype=np.uint8)
    bits = np.unpackbits(payload)
    n_pw = -(-bits.shape[0] // DATA_FIELD_BITS)
    bits = np.concatenate([bits, np.zeros(n_pw * DATA_FIELD_BITS - bits.shape[0], dtype=np.uint8)])
    weights = (1 << np.arange(DATA_FIELD_BITS - 1, -1, -1)).astype(np.int64)
    pw = (bits.reshape(n_pw, DATA_FIELD_BITS).astype(np.int64) @ weights).astype(np.uint32)
    side = [len(c.aperture_changes)]
    for tick, kk in c.aperture_changes:
        side += [int(tick), int(kk)]
    side.append(len(c.payload))
    if max(side) >= 1 << DATA_FIELD_BITS:
        raise CompressionError("a dpcm side-information field does not fit a 26-bit word")
    data = np.concatenate([np.array(side, dtype=np.uint32), pw])
    header = BlockHeader(
        id_code=id_code,
        codec="dpcm",
        value_bits=c.predictor,
        flags=int(c.coder),
        t_first_s=c.t_first_s,
        period_s=c.period_s,
        n_samples=c.n_samples,
        n_data_words=int(data.shape[0]),
        reference_lsb=c.first_lsb,
    ).pack()
    return np.concatenate([header, data])


def unpack_dpcm(words) -> tuple[BlockHeader, DpcmCompressed, int]:
    """Read one modern-codec block; returns the header, the block and the words consumed."""
    w = np.asarray(words, dtype=np.int64)
    h = BlockHeader.unpack(w)
    if h.codec != "dpcm":
        raise CompressionError(f"expected a dpcm block, found codec {h.codec}")
    end = N_HEADER_WORDS + h.n_data_words
    if end > w.shape[0] or h.value_bits >= len(PREDICTORS) or h.flags >= _N_CODERS:
        raise CompressionError("dpcm block is cut short or names an unknown predictor or coder")
    data = w[N_HEADER_WORDS:end]
    m = int(data[0])
    changes = data[1 : 1 + 2 * m].reshape(m, 2)
    n_bytes = int(data[1 + 2 * m])
    pw = data[2 + 2 * m :]
    bits = ((pw[:, None] >> np.arange(DATA_FIELD_BITS - 1, -1, -1)) & 1).astype(np.uint8).ravel()
    payload = np.packbits(bits[: 8 * n_bytes]).tobytes()
    c = DpcmCompressed(
        n_samples=h.n_samples,
        first_lsb=h.reference_lsb,
        predictor=h.value_bits,
        coder=int(h.flags),
        aperture_changes=changes.astype(np.int64),
        payload=payload,
        t_first_s=h.t_first_s,
        period_s=h.period_s,
    )
    return h, c, end

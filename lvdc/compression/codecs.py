"""The four classic redundancy-reduction codecs: ZOP, ZOI, FOP and FOI (fan).

Definitions follow section 1.2 of ``shared/reference/compression-anchors.md`` exactly, in
integer LSB arithmetic with ``<=`` comparisons, so every reconstructed sample satisfies
``|x̂_i - x_i| <= K_i`` where ``K_i`` is the aperture half-width at sample ``i`` (it may vary with
time: the downlink's buffer control widens it when the buffer fills, Medlin 1968).

===== ===================================== ============================ ==========================
codec transmitted tuples                       reconstruction               delay
===== ===================================== ============================ ==========================
zop   (i, x_i) actual samples                  sample-and-hold              none
zoi   (end index of run, value in run box)     hold over the run            until the run closes
fop   (i, x_i) actual samples                  continue the ramp (closed)   none
foi   (i, x_i) segment end points (samples)    straight lines between them  until the segment closes
===== ===================================== ============================ ==========================

The encoder works on one uniformly sampled block (tick ``i`` at ``t_first_s + i * period_s``); the
receiver needs only the tuples, never the aperture. Implementation choice: the encoders are
inherently sequential (each decision depends on state left by the previous sample), so they are
``numba`` loops (``_kernels.py``); the decoders are NumPy gathers and interpolations, except FOP's
closed-loop recurrence which is a compiled loop too.

>>> import numpy as np
>>> x = np.array([0, 1, 2, 10, 10, 11, 30])
>>> c = encode(x, 1, "zop")
>>> c.index.tolist(), c.value_lsb.tolist()
([0, 2, 3, 6], [0, 2, 10, 30])
>>> reconstruct(c).tolist()
[0.0, 0.0, 2.0, 10.0, 10.0, 10.0, 30.0]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lvdc.compression import _kernels
from lvdc.errors import CompressionError

__all__ = [
    "CODECS",
    "MAX_ABS_SAMPLE_LSB",
    "MAX_APERTURE_LSB",
    "CompressedSeries",
    "as_aperture_array",
    "as_samples",
    "decode",
    "encode",
    "reconstruct",
]

#: Codec names, in the order of the anchors' table (section 1.2).
CODECS: tuple[str, ...] = ("zop", "zoi", "fop", "foi")

#: Bounds that keep the fan's cross-multiplied slope tests inside int64 (|dx| * ticks < 2**63).
#: A 26-bit LVDC word holds at most 2**25 in magnitude, far inside this.
MAX_ABS_SAMPLE_LSB = 2**30 - 1
MAX_APERTURE_LSB = 2**30 - 1
_MAX_SAMPLES = 2**31 - 1

#: Reconstruction between ticks: hold for the zero-order codecs, straight line for first order.
_HOLD = {"zop": True, "zoi": True, "fop": False, "foi": False}


@dataclass(frozen=True, slots=True, kw_only=True)
class CompressedSeries:
    """The non-redundant tuples of one uniformly sampled block of one quantity.

    Attributes
    ----------
    codec : str
        One of :data:`CODECS`.
    n_samples : int
        Number of original samples (ticks) in the block.
    index : numpy.ndarray
        int64 tick index of every transmitted tuple, strictly increasing. For ``zoi`` it is the
        last tick of each run; for the others the tick of the transmitted sample.
    value_lsb : numpy.ndarray
        int64 transmitted value of each tuple, in LSB of the quantity.
    t_first_s : float
        Mission time of tick 0, s from guidance reference release.
    period_s : float
        Time between ticks, s.
    """

    codec: str
    n_samples: int
    index: np.ndarray
    value_lsb: np.ndarray
    t_first_s: float = 0.0
    period_s: float = 1.0

    @property
    def n_sent(self) -> int:
        """Number of transmitted tuples."""
        return int(self.index.shape[0])

    @property
    def t_sent_s(self) -> np.ndarray:
        """Time tag of every transmitted tuple, s from GRR."""
        return self.t_first_s + self.index * self.period_s

    @property
    def emit_index(self) -> np.ndarray:
        """Tick at which the encoder can release each tuple (for buffer-fill modelling).

        ZOP and FOP send a sample when it arrives. ZOI knows a run's value only when the next
        sample breaks it, and the fan sends the end of a segment when the next sample falls outside
        the window, so their tuples come out one tick later; the last one at the block's end (flush).
        """
        idx = np.asarray(self.index, dtype=np.int64)
        if self.codec in ("zop", "fop") or idx.size == 0:
            return idx.copy()
        out = np.minimum(idx + 1, self.n_samples - 1)
        if self.codec == "foi":
            out[0] = 0  # the first sample is the first origin, sent at once
        return out

    @property
    def sample_ratio(self) -> float:
        """Sample compression ratio N / M (not the bit ratio; see ``layout.count_words``)."""
        return self.n_samples / max(self.n_sent, 1)


def as_samples(samples_lsb) -> np.ndarray:
    """Validate integer samples in LSB and return them as a contiguous int64 array.

    Raises
    ------
    CompressionError
        If the input is not 1-D, holds non-integers or NaN, or exceeds :data:`MAX_ABS_SAMPLE_LSB`.
    """
    x = np.asarray(samples_lsb)
    if x.ndim != 1:
        raise CompressionError(f"samples must be a 1-D array, found shape {x.shape}")
    if x.shape[0] > _MAX_SAMPLES:
        raise CompressionError(f"at most {_MAX_SAMPLES} samples per block, found {x.shape[0]}")
    if x.dtype.kind == "f":
        if not np.all(np.isfinite(x)):
            bad = int(np.flatnonzero(~np.isfinite(x))[0])
            raise CompressionError(f"samples must be finite integers in LSB; sample {bad} is {x[bad]}")
        if np.any(x != np.round(x)):
            bad = int(np.flatnonzero(x != np.round(x))[0])
            raise CompressionError(
                f"samples must be integers in LSB (quantize first); sample {bad} is {x[bad]}"
            )
    elif x.dtype.kind not in "iub":
        raise CompressionError(f"samples must be integers in LSB, found dtype {x.dtype}")
    # integers: the extremes, not a float copy (issue 17: two temporaries per block cost a short
    # block's dpcm search ~1 % on fresh pages); the float copy only to name the bad sample
    if x.size and (
        max(abs(int(x.max())), abs(int(x.min()))) > MAX_ABS_SAMPLE_LSB
        if x.dtype.kind in "iub"
        else np.max(np.abs(x.astype(np.float64))) > MAX_ABS_SAMPLE_LSB
    ):
        bad = int(np.argmax(np.abs(x.astype(np.float64))))
        raise CompressionError(
            f"|sample| must be <= {MAX_ABS_SAMPLE_LSB} LSB; sample {bad} is {x[bad]}"
        )
    return np.ascontiguousarray(x, dtype=np.int64)


def as_aperture_array(aperture_lsb, n_samples: int) -> np.ndarray:
    """Broadcast a scalar or per-sample aperture (half-width, LSB) to a validated int64 array.

    Raises
    ------
    CompressionError
        If the aperture is negative, not an integer, too large or of the wrong length.
    """
    k = np.asarray(aperture_lsb)
    if k.ndim == 0:
        k = np.full(n_samples, k)
    elif k.ndim != 1 or k.shape[0] != n_samples:
        raise CompressionError(
            f"aperture must be a scalar or one value per sample ({n_samples}), found shape {k.shape}"
        )
    if k.dtype.kind == "f":
        if not np.all(np.isfinite(k)) or np.any(k != np.round(k)):
            raise CompressionError("aperture must be a whole number of LSB")
    elif k.dtype.kind not in "iub":
        raise CompressionError(f"aperture must be an integer number of LSB, found dtype {k.dtype}")
    k = np.ascontiguousarray(k, dtype=np.int64)
    if k.size and (k.min() < 0 or k.max() > MAX_APERTURE_LSB):
        bad = int(np.flatnonzero((k < 0) | (k > MAX_APERTURE_LSB))[0])
        raise CompressionError(
            f"aperture must be in [0, {MAX_APERTURE_LSB}] LSB; sample {bad} has {k[bad]}"
        )
    return k


def _check_codec(codec: str) -> None:
    if codec not in CODECS:
        raise CompressionError(f"unknown codec {codec!r}; expected one of {', '.join(CODECS)}")


def encode(
    samples_lsb,
    aperture_lsb,
    codec: str = "zop",
    *,
    t_first_s: float = 0.0,
    period_s: float = 1.0,
) -> CompressedSeries:
    """Encode one uniformly sampled block with a redundancy-reduction codec.

    Parameters
    ----------
    samples_lsb : array_like of int
        The quantity at its source rate, in LSB (raw word counts).
    aperture_lsb : int or array_like of int
        Aperture half-width K in LSB, a scalar or one value per sample (time-varying aperture).
        Every reconstructed sample is within K_i of sample i. ``0`` is lossless.
    codec : {"zop", "zoi", "fop", "foi"}
        The scheme (section 1.2 of the compression anchors).
    t_first_s : float
        Mission time of the first sample, s from GRR.
    period_s : float
        Sample period, s (> 0).

    Returns
    -------
    CompressedSeries
        The transmitted tuples. Deterministic: the same input gives the same tuples.

    Raises
    ------
    CompressionError
        On an unknown codec, non-integer or out-of-range samples or apertures, or a bad period.
    """
    _check_codec(codec)
    if not (np.isfinite(period_s) and period_s > 0):
        raise CompressionError(f"period_s must be a positive finite number, found {period_s}")
    if not np.isfinite(t_first_s):
        raise CompressionError(f"t_first_s must be finite, found {t_first_s}")
    x = as_samples(samples_lsb)
    k = as_aperture_array(aperture_lsb, x.shape[0])
    n = x.shape[0]
    if codec == "zoi":
        ends = np.empty(n, dtype=np.int64)
        vals = np.empty(n, dtype=np.int64)
        m = _kernels.zoi_encode(x, k, ends, vals)
        index, value = ends[:m].copy(), vals[:m].copy()
    else:
        out = np.empty(n, dtype=np.int64)
        kernel = {"zop": _kernels.zop_encode, "fop": _kernels.fop_encode, "foi": _kernels.foi_encode}
        m = kernel[codec](x, k, out)
        index = out[:m].copy()
        value = x[index]
    return CompressedSeries(
        codec=codec,
        n_samples=int(n),
        index=index,
        value_lsb=value,
        t_first_s=float(t_first_s),
        period_s=float(period_s),
    )


def reconstruct(compressed: CompressedSeries) -> np.ndarray:
    """Receiver-side reconstruction at every tick of the block (float64, LSB).

    Uses only the transmitted tuples. ZOP, ZOI and FOP give integers; the fan's straight lines give
    fractional values (the bound holds for the exact line, so they are not rounded).
    """
    c = compressed
    n = c.n_samples
    if n == 0:
        return np.empty(0, dtype=np.float64)
    idx = np.asarray(c.index, dtype=np.int64)
    val = np.asarray(c.value_lsb, dtype=np.int64)
    if c.codec == "zop":
        counts = np.diff(np.append(idx, n))
        return np.repeat(val, counts).astype(np.float64)
    if c.codec == "zoi":
        counts = np.diff(np.insert(idx, 0, -1))
        return np.repeat(val, counts).astype(np.float64)
    if c.codec == "fop":
        return _kernels.fop_reconstruct(n, idx, val).astype(np.float64)
    if c.codec == "foi":
        if idx.shape[0] == 1:
            return np.full(n, float(val[0]))
        ticks = np.arange(n, dtype=np.int64)
        seg = np.clip(np.searchsorted(idx, ticks, side="right") - 1, 0, idx.shape[0] - 2)
        i0, i1 = idx[seg], idx[seg + 1]
        v0, v1 = val[seg], val[seg + 1]
        # integer numerator first: one rounding, so points on integer lattice come out exact
        return v0 + ((v1 - v0) * (ticks - i0)) / (i1 - i0)
    _check_codec(c.codec)
    raise AssertionError("unreachable")


def decode(compressed: CompressedSeries, t_s) -> np.ndarray:
    """Reconstruct the quantity at any requested mission times.

    Parameters
    ----------
    compressed : CompressedSeries
        The transmitted tuples of one block.
    t_s : array_like of float
        Requested mission times, s from GRR.

    Returns
    -------
    numpy.ndarray
        float64 values in LSB; NaN outside [first tick, last tick]. Between ticks ZOP and ZOI hold
        the previous tick's value, FOP and FOI follow the straight line between ticks.
    """
    t = np.asarray(t_s, dtype=np.float64)
    c = compressed
    recon = reconstruct(c)
    out = np.full(t.shape, np.nan)
    if c.n_samples == 0:
        return out
    u = (t - c.t_first_s) / c.period_s
    # Ticks are computed from float times; allow a ~1e-9 tick slop so that a requested time
    # equal to a tick time maps onto that tick despite rounding.
    slop = 1e-9 * max(1.0, c.n_samples)
    inside = (u >= -slop) & (u <= c.n_samples - 1 + slop)
    ui = np.clip(u[inside], 0.0, c.n_samples - 1)
    if _HOLD[c.codec]:
        out[inside] = recon[np.floor(ui + slop).astype(np.int64).clip(0, c.n_samples - 1)]
    else:
        out[inside] = np.interp(ui, np.arange(c.n_samples, dtype=np.float64), recon)
    return out

"""Baselines of the compression study on the same samples: lossless coders, SZ3, and the floor.

Every function returns **bits per original sample**, counting everything the coder emits (frame
headers, Parquet footers), on the same integer LSB samples the LVDC codecs see. The raw baseline
word is the 26-bit LVDC data field (lvdc-telemetry.md); the lossless coders are fed the words as
little-endian int32 (the narrowest NumPy container), so their numbers include zero-padding that a
good coder removes anyway.

* :func:`zstd_bits` - zstd (level 19, as in the anchors' section 5) on the raw words, via
  ``pyarrow.Codec`` (no new dependency).
* :func:`parquet_bits` - a one-column Parquet file with ``DELTA_BINARY_PACKED`` or
  ``BYTE_STREAM_SPLIT`` plus zstd, dictionary off (else pyarrow ignores the encoding; anchors §3).
* :func:`sz3_bits` - SZ3 (``pysz``, the ``baselines`` extra, imported lazily) in ABS mode at the
  same absolute bound K; ``None`` when pysz is not installed.
* :func:`floor_bits` - the error-bounded information floor of the anchors' section 4.1:
  ``H0(prediction residual) - log2(2K + 1)``, an upper estimate of the Shannon lower bound for
  integer data with max error K, clamped at 0. The residual is the first difference (the
  anchors' own sanity check, ``floor_d1``); the second and third differences (line and parabola
  predictors) are tried too, and the floor is the smallest (each is an upper estimate of the
  floor, so the smallest is the best one). The third difference matters on the navigation words:
  in orbit they are smooth curves, and their second difference overstates the floor about 3x.

  The ``log2(2K+1)`` term is the counting bound: one reconstruction value stands for at most
  2K+1 distinct integers. When the residual only takes values on a coarse lattice (a staircase
  quantized at the gimbal resolver's ~520 LSB, accelerometer pulses of ~102 LSB) a window of width
  2K+1 holds fewer residual values, so the same argument gives ``H0 - log2(c_K)`` with ``c_K`` the
  largest number of observed residual values inside any window of width 2K+1 (``c_K = 2K+1`` for
  dense residuals, so the anchors' formula is the special case). ``floor`` uses ``c_K``; without it
  the floor of a staircase is 0 although every step costs information.
* :func:`ideal_tuple_bits` - what the tuples a classic codec chose would cost under an ideal
  zero-order code of their positions and value residuals (no headers): the best any fixed-table
  variable-length layout of those tuples can do (Huffman, the Apollo "2-9" value code of APL 1969),
  so it shows how much of a classic codec's distance to the floor is its sample selection and how
  much is the word layout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from lvdc.compression.codecs import as_samples
from lvdc.compression.layout import PREDICTORS, tuple_residuals
from lvdc.errors import CompressionError

__all__ = [
    "ideal_tuple_bits",
    "ZSTD_LEVEL",
    "Floor",
    "entropy_bits",
    "floor_bits",
    "parquet_bits",
    "sz3_available",
    "sz3_bits",
    "sz3_roundtrip",
    "zstd_bits",
]

#: zstd level used for every zstd measurement (the anchors' section 5 used 19 throughout).
ZSTD_LEVEL = 19

PARQUET_ENCODINGS = ("DELTA_BINARY_PACKED", "BYTE_STREAM_SPLIT")


def _raw_int32(x_lsb) -> np.ndarray:
    x = as_samples(x_lsb)
    if x.size and (x.min() < -(2**31) or x.max() >= 2**31):
        raise CompressionError("baseline samples must fit int32")
    return x.astype("<i4")


def zstd_bits(x_lsb, *, delta: bool = False, level: int = ZSTD_LEVEL) -> float:
    """zstd on the raw words (or on their first differences with ``delta=True``), bits/sample."""
    x = _raw_int32(x_lsb)
    if x.size == 0:
        return 0.0
    if delta:
        x = np.diff(x, prepend=np.int32(0)).astype("<i4")
    codec = pa.Codec("zstd", compression_level=level)
    return 8.0 * len(codec.compress(x.tobytes(), asbytes=True)) / x.size


def parquet_bits(x_lsb, encoding: str = "DELTA_BINARY_PACKED", *, level: int = ZSTD_LEVEL) -> float:
    """Size of a one-column Parquet file (zstd, footer included), bits/sample.

    Parameters
    ----------
    x_lsb : array_like of int
        Samples in LSB, stored as int32.
    encoding : {"DELTA_BINARY_PACKED", "BYTE_STREAM_SPLIT"}
        Parquet column encoding.
    """
    if encoding not in PARQUET_ENCODINGS:
        raise CompressionError(f"encoding must be one of {PARQUET_ENCODINGS}, found {encoding!r}")
    x = _raw_int32(x_lsb)
    if x.size == 0:
        return 0.0
    table = pa.table({"x": pa.array(x, type=pa.int32())})
    sink = pa.BufferOutputStream()
    pq.write_table(
        table,
        sink,
        compression="zstd",
        compression_level=level,
        use_dictionary=False,
        column_encoding={"x": encoding},
    )
    return 8.0 * sink.getvalue().size / x.size


def sz3_available() -> bool:
    """Whether the optional ``pysz`` (SZ3) package can be imported."""
    try:
        import pysz  # noqa: F401
    except ImportError:
        return False
    return True


def sz3_roundtrip(x_lsb, aperture_lsb: int) -> tuple[float, np.ndarray] | None:
    """SZ3 at absolute error bound K (LSB) on the int32 words: bits per sample and the decoded words.

    ``None`` when pysz is not installed (``pip install lvdc[baselines]``).
    """
    try:
        from pysz import sz, szConfig, szErrorBoundMode
    except ImportError:
        return None
    x = _raw_int32(x_lsb)
    if int(aperture_lsb) < 0:
        raise CompressionError(f"aperture must be >= 0 LSB, found {aperture_lsb}")
    if x.size == 0:
        return 0.0, np.zeros(0, dtype=np.int64)
    conf = szConfig()
    conf.setDims(x.size)
    conf.errorBoundMode = szErrorBoundMode.ABS
    conf.absErrorBound = float(aperture_lsb)
    buf, _ = sz.compress(np.ascontiguousarray(x), conf)
    y, _ = sz.decompress(buf, np.int32, x.shape)
    return 8.0 * buf.size / x.size, y.astype(np.int64)


def sz3_bits(x_lsb, aperture_lsb: int) -> tuple[float, float] | None:
    """SZ3 at absolute error bound K (LSB) on the int32 words.

    Returns
    -------
    (bits_per_sample, max_abs_error_lsb) or None
        ``None`` when pysz is not installed (``pip install lvdc[baselines]``).
    """
    rt = sz3_roundtrip(x_lsb, aperture_lsb)
    if rt is None:
        return None
    bits, y = rt
    x = _raw_int32(x_lsb).astype(np.int64)
    return bits, float(np.max(np.abs(y - x))) if x.size else 0.0


def entropy_bits(symbols) -> float:
    """Zero-order (empirical) entropy H0 of a symbol sequence, bits/symbol."""
    s = np.asarray(symbols)
    if s.size == 0:
        return 0.0
    _, counts = np.unique(s, return_counts=True)
    p = counts / s.size
    return float(-(p * np.log2(p)).sum())


@dataclass(frozen=True, slots=True, kw_only=True)
class Floor:
    """The error-bounded information floor estimate, bits per sample.

    Attributes
    ----------
    h0_d1, h0_d2, h0_d3 : float
        H0 of the first, second and third differences of the integer samples.
    floor_d1 : float
        ``max(0, h0_d1 - log2(2K+1))``: the anchors' definition (section 4.1 sanity check).
    floor : float
        ``max(0, min over d1, d2, d3 of H0 - log2(c_K))``: lattice-aware (``c_K`` below) and using
        the best of the three predictors; not always below ``floor_d1`` (on a lattice ``c_K < 2K+1``).
    """

    h0_d1: float
    h0_d2: float
    h0_d3: float
    floor_d1: float
    floor: float


#: Differences tried by the floor: hold, line and parabola predictors (orders 1-3).
_FLOOR_ORDERS = 3


def _window_count(residual: np.ndarray, k: int) -> int:
    """Most distinct residual values inside any window of width 2K+1 (at most 2K+1)."""
    u = np.unique(residual)
    if u.size == 0:
        return 1
    return int(np.max(np.searchsorted(u, u + 2 * k, side="right") - np.arange(u.size)))


def floor_bits(x_lsb, aperture_lsb: int) -> Floor:
    """Information floor for integer samples coded with max error ``aperture_lsb``.

    Parameters
    ----------
    x_lsb : array_like of int
        Samples in LSB.
    aperture_lsb : int
        Max error K in LSB (>= 0).
    """
    x = as_samples(x_lsb)
    k = int(aperture_lsb)
    if k < 0:
        raise CompressionError(f"aperture must be >= 0 LSB, found {aperture_lsb}")
    h = []
    est = []
    for order in range(1, _FLOOR_ORDERS + 1):
        if x.size > order:
            d = np.diff(x, order)
            h.append(entropy_bits(d))
            est.append(h[-1] - math.log2(_window_count(d, k)))
        else:  # too short for this difference: fall back to the previous order
            h.append(h[-1] if h else 0.0)
            est.append(est[-1] if est else 0.0)
    cell = math.log2(2 * k + 1)
    return Floor(h0_d1=h[0], h0_d2=h[1], h0_d3=h[2], floor_d1=max(0.0, h[0] - cell), floor=max(0.0, min(est)))


def _binary_entropy(p: float) -> float:
    return 0.0 if p <= 0.0 or p >= 1.0 else -(p * math.log2(p) + (1.0 - p) * math.log2(1.0 - p))


def ideal_tuple_bits(index, value, n_samples: int) -> float:
    """Bits for a block's tuples under an ideal zero-order code (total, headers excluded).

    Two idealized codes, the cheaper counted, each with the best of the layout's predictors:
    every tuple's (tick gap, value residual) pair from one memoryless table, ``M * H0(pairs)``
    (the anchors' "ideal gap code", section 1.3, with the value word replaced by its entropy); or a
    memoryless send/skip flag per sample plus the residuals, ``N * H_b(M/N) + M * H0(residual)``.
    The word layout codes each pair with a fixed codeword (its skip units, delta unit and any
    escape), so it can never go below the first: this is the best any per-tuple, one-table layout
    of these tuples can do (a Huffman table, the Apollo "2-9" value code of APL 1969).

    Parameters
    ----------
    index, value : array_like of int
        The transmitted tuples (tick, LSB).
    n_samples : int
        Original samples the block covers.
    """
    idx = np.asarray(index, dtype=np.int64)
    m = int(idx.size)
    if m == 0 or n_samples <= 0:
        return 0.0
    if m > n_samples:
        raise CompressionError(f"{m} tuples cannot come from {n_samples} samples")
    flags = n_samples * _binary_entropy(m / n_samples)
    best = math.inf
    for p in PREDICTORS:
        gaps, resid = tuple_residuals(idx, value, p)
        pairs = (gaps << 28) | (resid + (1 << 27))  # gaps < 2**27, |resid| <= 2**26: one int64 key
        best = min(best, m * entropy_bits(pairs), flags + m * entropy_bits(resid))
    return float(best)

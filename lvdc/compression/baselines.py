"""Baselines measured on the same samples: general-purpose lossless coders, SZ3, and the floor.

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
  anchors' own sanity check, ``floor_d1``); the second difference is reported too, and the floor is
  the smaller of the two (both are upper estimates of the floor, so the smaller is the better one).

  The ``log2(2K+1)`` term is the counting bound: one reconstruction value stands for at most
  2K+1 distinct integers. When the residual only takes values on a coarse lattice (a staircase
  quantized at the gimbal resolver's ~520 LSB, accelerometer pulses of ~102 LSB) a window of width
  2K+1 holds fewer residual values, so the same argument gives ``H0 - log2(c_K)`` with ``c_K`` the
  largest number of observed residual values inside any window of width 2K+1 (``c_K = 2K+1`` for
  dense residuals, so the anchors' formula is the special case). ``floor`` uses ``c_K``; without it
  the floor of a staircase is 0 although every step costs information.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from lvdc.compression.codecs import as_samples
from lvdc.errors import CompressionError

__all__ = [
    "ZSTD_LEVEL",
    "Floor",
    "entropy_bits",
    "floor_bits",
    "parquet_bits",
    "sz3_available",
    "sz3_bits",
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


def sz3_bits(x_lsb, aperture_lsb: int) -> tuple[float, float] | None:
    """SZ3 at absolute error bound K (LSB) on the int32 words.

    Returns
    -------
    (bits_per_sample, max_abs_error_lsb) or None
        ``None`` when pysz is not installed (``pip install lvdc[baselines]``).
    """
    try:
        from pysz import sz, szConfig, szErrorBoundMode
    except ImportError:
        return None
    x = _raw_int32(x_lsb)
    if x.size == 0:
        return (0.0, 0.0)
    if int(aperture_lsb) < 0:
        raise CompressionError(f"aperture must be >= 0 LSB, found {aperture_lsb}")
    conf = szConfig()
    conf.setDims(x.size)
    conf.errorBoundMode = szErrorBoundMode.ABS
    conf.absErrorBound = float(aperture_lsb)
    buf, _ = sz.compress(np.ascontiguousarray(x), conf)
    y, _ = sz.decompress(buf, np.int32, x.shape)
    err = float(np.max(np.abs(y.astype(np.int64) - x.astype(np.int64))))
    return 8.0 * buf.size / x.size, err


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
    h0_d1, h0_d2 : float
        H0 of the first and second differences of the integer samples.
    floor_d1 : float
        ``max(0, h0_d1 - log2(2K+1))``: the anchors' definition (section 4.1 sanity check).
    floor : float
        ``max(0, min over d1, d2 of H0 - log2(c_K))``: lattice-aware (``c_K`` below) and using the
        better of the two predictors; not always below ``floor_d1`` (on a lattice ``c_K < 2K+1``).
    """

    h0_d1: float
    h0_d2: float
    floor_d1: float
    floor: float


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
    d1 = np.diff(x)
    d2 = np.diff(x, 2)
    h1 = entropy_bits(d1) if x.size > 1 else 0.0
    h2 = entropy_bits(d2) if x.size > 2 else h1
    cell = math.log2(2 * k + 1)
    best = min(
        h1 - math.log2(_window_count(d1, k)),
        h2 - math.log2(_window_count(d2, k)) if x.size > 2 else h1,
    )
    return Floor(h0_d1=h1, h0_d2=h2, floor_d1=max(0.0, h1 - cell), floor=max(0.0, best))

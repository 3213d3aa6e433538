"""Compiled inner loop of the recording reader: frame CRCs.

CRC-32 (IEEE 802.3, as zlib.crc32) of many equal-length frame bodies in one compiled call.

The reader checks one CRC per frame; a Python call per frame (zlib.crc32 on a memoryview slice)
costs more than the CRC itself at 340-byte frames, so the loop over frames is compiled with numba
(slicing-by-8, table-driven). ``tests/test_recording.py`` checks it against zlib.crc32.

Start-up (issue 17): importing numba costs ~160 ms, more than reading a small recording, so this
module does not import it. A small batch (``_COMPILED_MIN_FRAMES``) is checked with ``zlib.crc32``
per frame; only a large batch imports numba and compiles (or loads from cache) the kernel.
"""

from __future__ import annotations

import zlib

import numpy as np

__all__ = ["crc32_frames"]

# Below this many frames a Python loop of zlib.crc32 (~0.3 us a frame) costs less than importing
# numba; the reader's 8 MiB chunks hold ~24,000 340-byte frames, so big files use the kernel.
_COMPILED_MIN_FRAMES = 4096


def _tables() -> np.ndarray:
    t = np.zeros((8, 256), dtype=np.uint32)
    for i in range(256):
        c = i
        for _ in range(8):
            c = (c >> 1) ^ 0xEDB88320 if c & 1 else c >> 1  # reflected IEEE polynomial
        t[0, i] = c
    for i in range(256):
        for k in range(1, 8):
            prev = int(t[k - 1, i])
            t[k, i] = (prev >> 8) ^ int(t[0, prev & 0xFF])
    return t


_T = None  # the slicing-by-8 tables, built with the kernel
_KERNEL = None


def _kernel():
    """The compiled kernel, built on first use: the numba import lives here, not at module level,
    so that commands on small files (``lvdc info``, ``lvdc --help``) never pay for it."""
    global _KERNEL, _T
    if _KERNEL is None:
        from numba import njit

        _T = _tables()
        _KERNEL = njit(cache=True, nogil=True)(_crc_frames_py)
    return _KERNEL


def _crc_frames_py(buf, start, frame_bytes, n, lo, hi, t):  # pragma: no cover - compiled
    out = np.empty(n, np.uint32)
    m8 = np.uint32(0xFF)
    for f in range(n):
        c = np.uint32(0xFFFFFFFF)
        p = start + f * frame_bytes + lo
        end = start + f * frame_bytes + hi
        while p + 8 <= end:
            c ^= (np.uint32(buf[p]) | (np.uint32(buf[p + 1]) << np.uint32(8))
                  | (np.uint32(buf[p + 2]) << np.uint32(16)) | (np.uint32(buf[p + 3]) << np.uint32(24)))
            c = (t[7, c & m8] ^ t[6, (c >> np.uint32(8)) & m8] ^ t[5, (c >> np.uint32(16)) & m8]
                 ^ t[4, c >> np.uint32(24)] ^ t[3, buf[p + 4]] ^ t[2, buf[p + 5]] ^ t[1, buf[p + 6]]
                 ^ t[0, buf[p + 7]])
            p += 8
        while p < end:
            c = t[0, (c ^ np.uint32(buf[p])) & m8] ^ (c >> np.uint32(8))
            p += 1
        out[f] = c ^ np.uint32(0xFFFFFFFF)
    return out


def crc32_frames(buf: np.ndarray, start: int, frame_bytes: int, n: int, lo: int, hi: int) -> np.ndarray:
    """CRC-32 of ``buf[start + f*frame_bytes + lo : start + f*frame_bytes + hi]`` for f < n."""
    if n == 0:
        return np.empty(0, np.uint32)
    if n < _COMPILED_MIN_FRAMES:
        return _crc32_frames_zlib(buf, start, frame_bytes, n, lo, hi)
    kernel = _kernel()
    return kernel(buf, start, frame_bytes, n, lo, hi, _T)


def _crc32_frames_zlib(buf: np.ndarray, start: int, frame_bytes: int, n: int, lo: int, hi: int) -> np.ndarray:
    """The small-batch path: one zlib.crc32 per frame (same values as the kernel)."""
    mv = memoryview(buf).cast("B")
    crc = zlib.crc32
    base = start + lo
    ln = hi - lo
    return np.fromiter((crc(mv[base + f * frame_bytes : base + f * frame_bytes + ln]) for f in range(n)),
                       dtype=np.uint32, count=n)

"""Freed memory kept for reuse during a large decode (issue 17): :func:`keep_freed_memory`.

A decode works through batches of about a million words, and every NumPy step over a batch
allocates and frees arrays of 1-40 MB. glibc's ``malloc`` serves the largest with fresh ``mmap``
pages (above its mmap threshold, which it raises by itself up to 32 MB) and gives a free heap top
over twice that threshold back to the kernel, so a batch's arrays are faulted in anew, page by
page, after the last batch's were freed. On the development machine (a VM, where a page fault
is dear) a 50 M-word archive build (``bench/bench_archive.py``, 1 worker) made 139,500 minor page
faults; inside this block 64,000, and its system time fell from 4-6 s to 1-3 s of 17-21 s CPU
(timings noisy: other work shared the cores). Peak memory: 705 MB against 683 MB.

Inside :func:`keep_freed_memory` the mmap threshold is fixed at 32 MB (glibc's ceiling for it on
64-bit) and the heap is not trimmed, so freed memory serves the next batch; when the block ends
the trim threshold is set to 64 MB (twice the mmap threshold: glibc's own rule) and
``malloc_trim(0)`` hands what was freed back to the kernel. The mmap threshold stays fixed at 32
MB: glibc cannot be told to adjust it again, and 32 MB is where its own adjustment ends for a
program that frees large arrays. Nothing happens where the C library has no ``mallopt`` (macOS,
musl): the thresholds are an optimisation, never needed for a correct result.

Inside the block NumPy also stops asking for transparent huge pages for its large arrays (its
``madvise(MADV_HUGEPAGE)`` on arrays of 4 MiB and more; the runtime form of NumPy's documented
``NUMPY_MADVISE_HUGEPAGE=0``, left alone when the user has set that variable). On a kernel in THP
"madvise" mode the first touch of each such page zeroes 2 MiB, and arrays made on worker threads
come from per-thread heaps that glibc unmaps when they empty, whatever the thresholds: a 2-worker
build on the development machine spent 36 % of its samples in ``clear_page_erms`` under
``do_huge_pmd_anonymous_page`` (perf); 20 M words, 2 workers: system time 2.4-6.1 s -> 0.6-1.0 s,
wall 4.2-6.7 s -> 3.1-3.7 s (issue 17).

Process-wide by nature (the heap is the process's): the first block to enter sets the
thresholds, the last to leave restores them. This module sits at the bottom of the arrows: it
imports nothing from lvdc.
"""

from __future__ import annotations

import os
import sys
import threading
from contextlib import contextmanager
from typing import Iterator

__all__ = ["keep_freed_memory", "return_freed_memory"]

# glibc <malloc.h>
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
_MMAP_THRESHOLD_BYTES = 32 << 20  # DEFAULT_MMAP_THRESHOLD_MAX on 64-bit: the largest glibc accepts
_TRIM_DURING_BYTES = 2**31 - 1  # (mallopt takes a C int) in effect never: no trim while a decode runs
_TRIM_AFTER_BYTES = 2 * _MMAP_THRESHOLD_BYTES  # glibc's own rule: twice the mmap threshold

_lock = threading.Lock()
_depth = [0]
_numpy_was = [None]  # NumPy's huge-page setting before the outermost block (None: not changed)


def _libc():
    try:
        import ctypes

        libc = ctypes.CDLL(None)
        return libc if hasattr(libc, "mallopt") and hasattr(libc, "malloc_trim") else None
    except (OSError, AttributeError):
        return None


def _numpy_huge_pages(enabled: bool) -> bool | None:
    """Set NumPy's huge-page advice if NumPy is loaded and the user has not chosen it; the setting
    before, or None when nothing was changed."""
    if "NUMPY_MADVISE_HUGEPAGE" in os.environ or "numpy" not in sys.modules:
        return None
    try:
        from numpy._core.multiarray import _set_madvise_hugepage
    except ImportError:  # pragma: no cover - NumPy 1.x
        try:
            from numpy.core.multiarray import _set_madvise_hugepage
        except ImportError:
            return None
    return bool(_set_madvise_hugepage(enabled))


@contextmanager
def keep_freed_memory() -> Iterator[bool]:
    """Within this block freed memory stays in the process for reuse and NumPy's large arrays are
    not advised into huge pages (see the module's text); yields whether the C library took the
    heap setting (glibc) or the heap is as it was."""
    libc = _libc()
    with _lock:
        if _depth[0] == 0:
            _numpy_was[0] = _numpy_huge_pages(False)
            if libc is not None:
                libc.mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_BYTES)
                libc.mallopt(_M_TRIM_THRESHOLD, _TRIM_DURING_BYTES)
        _depth[0] += 1
    try:
        yield libc is not None
    finally:
        with _lock:
            _depth[0] -= 1
            if _depth[0] == 0:
                if _numpy_was[0] is not None:
                    _numpy_huge_pages(_numpy_was[0])
                    _numpy_was[0] = None
                if libc is not None:
                    libc.mallopt(_M_TRIM_THRESHOLD, _TRIM_AFTER_BYTES)
                    libc.malloc_trim(0)


def return_freed_memory() -> None:
    """Hand the heap's free memory back to the kernel now (glibc ``malloc_trim``; nothing elsewhere):
    before a step whose peak the user meets, after one that freed much (the MCAP export after the
    decode in ``lvdc decode --mcap``)."""
    libc = _libc()
    if libc is not None:
        libc.malloc_trim(0)

"""The C allocator's settings for a process that moves camera images (docs/speed.md, "The
controller's frame pair").

glibc hands a large block back to the system as soon as the top of the heap is free again, and
maps blocks above its threshold afresh each time: every 230 kB image encoded, received or decoded
is then faulted in page by page, a few times the cost of copying it (a decoded image 0.2 ms
against 0.7 ms here). Keeping freed memory and serving such blocks from the heap lets the next
image reuse the pages; the heap stays at its high-water mark, a few images' worth.
"""

from __future__ import annotations

import ctypes

__all__ = ["keep_freed_memory"]

_M_TRIM_THRESHOLD = -1  # mallopt parameters (malloc.h)
_M_MMAP_THRESHOLD = -3
_TRIM_THRESHOLD_BYTES = 64 * 2**20
_MMAP_THRESHOLD_BYTES = 16 * 2**20  # above the largest image (MAX_IMAGE_BYTES, 8 MiB)


def keep_freed_memory() -> bool:
    """Ask glibc to keep freed memory and to serve blocks below 16 MiB from the heap. Returns
    whether it could (False with another C library: nothing is changed)."""
    try:
        mallopt = ctypes.CDLL(None).mallopt  # the C library the interpreter runs on
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return bool(mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD_BYTES)) and bool(
        mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_BYTES)
    )

"""glibc's allocator told to keep freed memory for reuse instead of handing it back to the system.

By default glibc serves a large block (over 128 KiB, rising as it sees them) by a fresh mmap and unmaps it when
freed, so every tensor of that size that a step allocates, fills and frees costs a page fault per 4 KiB page on
its first touch. The Sem-SLAM loop does that thousands of times a second (perf: the faults fall in PyTorch's copy
and fill kernels), and the kernel's time became a third of the CPU's. Serving blocks up to 32 MiB from the heap
and trimming the heap only beyond 1 GiB free keeps those pages mapped.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # mallopt's parameter numbers (malloc.h)
MMAP_THRESHOLD = 32 * 1024 * 1024  # glibc's upper limit on 64-bit systems
TRIM_THRESHOLD = 1024 * 1024 * 1024
OPT_OUT = "SEMMAP_SYSTEM_MALLOC"  # set to 1 to leave glibc's defaults


def keep_freed_memory() -> bool:
    """Set glibc's mmap and trim thresholds (see the module docstring) -> whether they were set: False off Linux,
    on another C library, with SEMMAP_SYSTEM_MALLOC=1, or where glibc's own MALLOC_* settings are given."""
    if not sys.platform.startswith("linux") or os.environ.get(OPT_OUT) == "1":
        return False
    if any(name in os.environ for name in ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "GLIBC_TUNABLES")):
        return False  # the user chose
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))

"""Give freed heap memory back to the operating system.

glibc's malloc keeps freed memory in its arenas, and it raises its mmap threshold after large
blocks are freed, so the buffers of a large forward pass (64 images) stay in the process's RSS
long after the load that needed them is gone. ``malloc_trim(0)`` returns the free parts of
every arena. The server calls it once after the model has been idle a while (see
``DynamicBatcher``'s ``on_idle``), never on a request's path; ``benchmarks/bench_load.py``
measures the effect (RSS after the sessions are deleted, against the baseline).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools


@functools.cache
def _malloc_trim() -> ctypes._CFuncPtr | None:  # type: ignore[name-defined]
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    try:
        trim = ctypes.CDLL(name).malloc_trim  # glibc only; musl and macOS have none
    except (OSError, AttributeError):
        return None
    trim.argtypes = [ctypes.c_size_t]
    trim.restype = ctypes.c_int
    return trim


def release_memory() -> bool:
    """``malloc_trim(0)`` where the C library has it; returns whether memory was released."""
    trim = _malloc_trim()
    return bool(trim(0)) if trim is not None else False

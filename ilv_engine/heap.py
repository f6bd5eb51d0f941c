"""Handing the memory a frame freed back to the system (glibc's ``malloc_trim``).

glibc gives each thread that allocates its own arena (up to 8 a core) and keeps what a thread frees
there for that thread's next allocation. The viewport's shading threads and the records thread free
a frame's temporaries (tens of MB at 1280 x 800) in their arenas, and the process's resident size
grows by every arena's high-water mark, not by one frame's. ``trim`` returns the whole free pages of
every arena (glibc >= 2.8 trims them all); the viewport session calls it when the camera stops (6-10
ms at 1280 x 800: it lowers what a still viewport holds, not a frame's peak, which is inside one
frame). Elsewhere (macOS, Windows, musl) it does nothing: their allocators return memory on their
own terms.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import sys

_trim = None
if sys.platform.startswith("linux"):
    try:
        _libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        _trim = _libc.malloc_trim
        _trim.argtypes = [ctypes.c_size_t]
        _trim.restype = ctypes.c_int
    except (OSError, AttributeError):  # (not glibc)
        _trim = None


def available():
    """Whether ``trim`` can return memory here (Linux with glibc)."""
    return _trim is not None


def trim():
    """Return the free memory of every malloc arena to the system; True where it returned some."""
    if _trim is None:
        return False
    return bool(_trim(0))

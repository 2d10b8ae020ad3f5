"""Keeping freed memory for the next big message (glibc malloc settings).

A fetch reply of a babble run is a bytes object of about 2 MB, and decoding it makes
another of the same size; both are freed once the message has been handled. With glibc's
default settings malloc then unmaps such a block, or gives the top of the heap back to
the kernel, so the next message of that size runs through freshly zeroed pages, one page
fault per 4 KiB: encoding and decoding a 1.9 MB message over and over took 1.5 ms a
message that way (about 900 page faults) instead of 0.33 ms (none), on the development VM.

`keep_freed_memory` asks malloc to serve blocks up to the largest message from the heap
and to keep that much free memory at the heap's top instead of returning it: at most
MAX_MESSAGE_BYTES of memory a process no longer uses stays mapped to it. The daemon,
`g2p` and the benchmark runner call it once at start. Elsewhere than glibc (musl, macOS)
there is no mallopt and nothing changes.
"""

from __future__ import annotations

import ctypes

from protocol.limits import MAX_MESSAGE_BYTES

#: mallopt parameters (glibc's malloc.h)
M_TOP_PAD = -2
M_MMAP_THRESHOLD = -3


def keep_freed_memory(keep_bytes: int = MAX_MESSAGE_BYTES) -> list[str]:
    """Set malloc's mmap threshold and top pad to `keep_bytes`; returns what was applied
    or refused, one line per setting (for the daemon's log)."""
    try:  # the C library the interpreter itself is linked with
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        mallopt = None
    if mallopt is None:
        return ["malloc settings: no mallopt in this C library, left as they are"]
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    lines = []
    for param, label in ((M_MMAP_THRESHOLD, "mmap threshold"), (M_TOP_PAD, "top pad")):
        done = mallopt(param, keep_bytes) == 1  # e.g. a 32-bit glibc caps the threshold lower
        lines.append(f"{'applied' if done else 'refused'} malloc {label} {keep_bytes} bytes")
    return lines

"""glibc malloc kept from mapping and unmapping a fresh multi-MB block for every large message.

A 1440x1080 rgb8 image is a 4.7 MB bytes object at every step (protobuf serialization, a received payload, a
CDR message); glibc serves blocks that large with mmap and returns them with munmap unless its dynamic
threshold has grown past them, and then every new block page-faults in again (~1150 faults, measured 4.4 ms of
CPU for one SerializeToString of a frame instead of 0.35 ms on the 2-core VM at load ~20). Which one a process
gets depends on its history (glibc raises the threshold when a mapped block is freed, and stops adapting once
anything in the process sets a malloc parameter; which of these it was here is not pinned down): a sender
whose frames were copied into shared memory (bus/shm.py) ended up on the slow side after a ROS 2 bridge had
run beside it (back-to-back frames 190/s -> 28/s, and still 28/s after the bridge stopped).
`keep_large_blocks()` fixes the thresholds: blocks below MMAP_THRESHOLD come from the heap and freed memory up
to TRIM_THRESHOLD stays there for the next message (memory a process keeps: at most TRIM_THRESHOLD per malloc
arena beyond what it uses).

Once per process (every bus session's open calls it), glibc only (elsewhere it does nothing), and not when
the environment already sets MALLOC_MMAP_THRESHOLD_ or MALLOC_TRIM_THRESHOLD_ (the operator's choice wins).
"""
from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
import threading

log = logging.getLogger(__name__)

M_TRIM_THRESHOLD = -1          # glibc's <malloc.h>
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD = 32 << 20      # glibc's largest allowed value on 64-bit (HEAP_MAX_SIZE / 2)
TRIM_THRESHOLD = 128 << 20

_done = False
_lock = threading.Lock()


def keep_large_blocks() -> bool:
    """Set glibc's mmap and trim thresholds (see the module docstring) once; whether they are set now."""
    global _done
    with _lock:
        if _done:
            return True
        _done = True
        if os.environ.get("MALLOC_MMAP_THRESHOLD_") or os.environ.get("MALLOC_TRIM_THRESHOLD_"):
            return False
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
            mallopt = libc.mallopt
        except (OSError, AttributeError):
            return False                      # not glibc (musl, macOS): nothing to do
        mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
        ok = bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
        if not ok:
            log.debug("bus: glibc refused the malloc thresholds; large messages may page-fault in each time")
        return ok

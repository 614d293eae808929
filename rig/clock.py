"""Absolute-deadline sleeping: libc's clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME) through ctypes
(Python 3.11 has no time.clock_nanosleep), falling back to time.sleep where libc has none. Deadlines
are in time.monotonic() seconds, which is CLOCK_MONOTONIC on Linux."""

from __future__ import annotations

import ctypes
import ctypes.util
import time

CLOCK_MONOTONIC = 1
TIMER_ABSTIME = 1


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def _load():
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        fn = libc.clock_nanosleep
        fn.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.POINTER(_Timespec)]
        fn.restype = ctypes.c_int
        return fn
    except (OSError, AttributeError):
        return None


_clock_nanosleep = _load()


def sleep_until(deadline_s: float) -> None:
    """Sleep until time.monotonic() reaches deadline_s (no drift: the deadline is absolute)."""
    if _clock_nanosleep is None:
        delay = deadline_s - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        return
    ts = _Timespec(int(deadline_s), int((deadline_s % 1.0) * 1e9))
    while _clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, ctypes.byref(ts), None) == 4:  # EINTR: again
        pass

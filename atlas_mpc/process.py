"""Process-wide settings for real-time use, opt-in: importing atlas_mpc or building a
controller changes nothing in the process; the CLI and the benchmarks call
:func:`realtime_process_settings` once, first.
"""

from __future__ import annotations

import functools
import os


@functools.cache
def realtime_process_settings() -> dict[str, object]:
    """Apply the settings that keep the 10 ms loop free of jitter; returns what was set.

    - ``OPENBLAS_NUM_THREADS=1`` unless set: the controller's linear algebra is on
      matrices of a few hundred rows, where a second BLAS thread only adds jitter (a
      step's worst case fell from 22 to 7.5 ms on the 2-core machine). Effective only
      before NumPy is first imported.
    - glibc's allocator serves large blocks from the heap and keeps freed memory: the
      condensed QP's temporaries are a few hundred kB, above the default mmap
      threshold, and the page faults of fresh mappings were the largest source of
      step-time outliers (10–30 ms steps among 2.5 ms ones). A no-op off glibc.
    """
    import sys

    done: dict[str, object] = {}
    if "numpy" not in sys.modules and "OPENBLAS_NUM_THREADS" not in os.environ:
        os.environ["OPENBLAS_NUM_THREADS"] = "1"
        done["OPENBLAS_NUM_THREADS"] = "1"
    done["mallopt"] = _keep_temporaries_on_the_heap()
    return done


def _keep_temporaries_on_the_heap() -> bool:
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_THRESHOLD = -1, -2, -3  # glibc's malloc.h
    mallopt(M_MMAP_THRESHOLD, 64 << 20)
    mallopt(M_TRIM_THRESHOLD, 256 << 20)
    mallopt(M_TOP_PAD, 64 << 20)
    return True


#: An interrupt the CLI's signal handler raised, kept in case a library swallowed it
#: (CasADi's wrappers drop an exception raised by a handler inside one of their calls).
_pending_stop: BaseException | None = None


def request_stop(exc: BaseException) -> None:
    """Record an interrupt (the CLI's SIGINT/SIGTERM handlers); :func:`check_stop`
    raises it again at the next safe point."""
    global _pending_stop
    _pending_stop = exc


def check_stop() -> None:
    """Raise the recorded interrupt, if any (called between control periods and between
    tasks). Without a recorded one it does nothing: a library user's process is
    untouched."""
    if _pending_stop is not None:
        raise _pending_stop

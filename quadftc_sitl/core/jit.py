"""The one place the flight core meets numba.

Every per-step function of the core and of the laws is decorated with :func:`njit` (numba's
``njit(cache=True)``): compiled once, the machine code cached in ``__pycache__`` next to the
source, loaded from there by every later process. ``NUMBA_DISABLE_JIT=1`` runs the very same
source as plain Python (debugging, coverage); nothing in the core has a second hand-written copy.

Rules the compiled functions follow (so they stay readable and safe):
  * small float64 arrays with named indices for state, named tuples of floats for constants
    and gains (``g.lambda1``), one function per equation group citing its equation number;
  * nothing non-finite is handed to them unchecked: the Python shells (``Plant.accept``,
    ``AttitudeLaw.set_param``, ``decode_motors``...) check values before the call.
"""
from __future__ import annotations

import os
import sys
import time

from numba import njit as _numba_njit

JIT_DISABLED = os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0")


def njit(fn=None, **options):
    """``numba.njit(cache=True)`` (usable bare or with options)."""
    options.setdefault("cache", True)
    if fn is None:
        return lambda f: _numba_njit(**options)(f)
    return _numba_njit(**options)(fn)


def is_cached(*dispatchers) -> bool:
    """True if every dispatcher has a cache index on disk (a warm cache: no compile ahead)."""
    if JIT_DISABLED:
        return True
    for d in dispatchers:
        try:
            path = d._cache._cache_file._index_path
        except AttributeError:   # numba's cache layout changed: assume cold, say so once
            return False
        if not os.path.exists(path):
            return False
    return True


_announced: set[str] = set()


def warm(name: str, sentinels, run) -> None:
    """On a cold cache, compile now by ``run()`` (which calls the compiled functions once),
    saying so on stderr on one line with how long it took; on a warm one, nothing (numba loads
    each function from the cache on its first call)."""
    if name in _announced:
        return
    _announced.add(name)
    if is_cached(*sentinels):
        return   # loaded from the cache on first call
    print("quadftc: compiling the flight core (first run only)...", end="", file=sys.stderr,
          flush=True)
    t0 = time.perf_counter()
    run()
    print(f" done in {time.perf_counter() - t0:.1f} s (cached from now on)", file=sys.stderr,
          flush=True)

"""The one place the flight core meets numba.

Every per-step function of the core and of the laws is decorated with :func:`njit` (numba's
``njit(cache=True)``): compiled once, the machine code cached in ``__pycache__`` next to the
source, loaded from there by every later process. ``NUMBA_DISABLE_JIT=1`` runs the very same
source as plain Python (debugging, coverage); nothing in the core has a second hand-written copy.

Where the cache lives: numba keys a cached function on its own file's timestamp only, so a
change to a callee in another file (``wire.py`` inlined into a law's flight loop) would leave the
caller's cached machine code stale. So the cache directory is keyed by a hash of every source
file that compiled code comes from (``core/*.py``, ``controllers/*.py``; the only files this
module reads are those sources): ``quadftc_sitl/__pycache__/numba-<hash>/``, or under
``$NUMBA_CACHE_DIR`` if set, or ``~/.cache/quadftc_sitl`` if the package directory is read-only.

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
from numba.core import config as _numba_config
from numba.core import types as _numba_types
from numba.core.registry import CPUDispatcher as _CPUDispatcher

from .jitcache import cache_dir, source_hash  # noqa: F401  (numba-free: run's driver asks it)

JIT_DISABLED = os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0")


CACHE_DIR = cache_dir()
# read by numba when each dispatcher below is created (every core module imports this first)
_numba_config.CACHE_DIR = CACHE_DIR


class _Dispatcher(_CPUDispatcher):
    """numba's dispatcher, specialised on the types of the arguments a compiled caller passes,
    not on their values: numba types a constant (``HIL_STATE_QUATERNION_ID``, a literal ``1``)
    as ``Literal[int](1)`` and compiles the callee once per constant it is called with (a
    cold compile compiled ``record_into`` six times, ``get_uint`` six). One specialisation
    per argument type is also what lets two processes compile disjoint parts of the core
    into one cache at once (``sim._warm_up``): numba keeps a function's specialisations in
    one index file, which two processes adding different ones would race on."""

    def get_call_template(self, args, kws):
        return super().get_call_template(
            tuple(_numba_types.unliteral(a) for a in args),
            {k: _numba_types.unliteral(v) for k, v in kws.items()})


def _dispatcher(fn, options):
    d = _numba_njit(**options)(fn)
    if isinstance(d, _CPUDispatcher):   # (not under NUMBA_DISABLE_JIT: the plain function)
        d.__class__ = _Dispatcher       # the same object and state, one method more
    return d


def njit(fn=None, **options):
    """``numba.njit(cache=True)`` (usable bare or with options), specialised on argument
    types only (:class:`_Dispatcher`)."""
    options.setdefault("cache", True)
    if fn is None:
        return lambda f: _dispatcher(f, options)
    return _dispatcher(fn, options)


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
    """On a cold cache, compile now by ``run(stage)`` (which calls the compiled functions once,
    calling ``stage(label)`` after each part), saying so on stderr with each part as it is done
    and how long it all took; on a warm one, nothing (numba loads each function from the cache
    on its first call)."""
    if name in _announced:
        return
    _announced.add(name)
    if is_cached(*sentinels):
        return   # loaded from the cache on first call
    print("quadftc: compiling the flight core (first run only: ~20 s on 2 free cores, ~40 s on one; cached after):",
          end="", file=sys.stderr, flush=True)
    t0 = time.perf_counter()

    def stage(label: str) -> None:
        print(f" {label} ({time.perf_counter() - t0:.0f} s)", end="", file=sys.stderr,
              flush=True)

    run(stage)
    print(f", done in {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)


def assume_warm(name: str) -> None:
    """:func:`warm` of ``name`` does nothing in this process from now on (the second process of
    a cold compile, which compiles its part without compiling the whole again)."""
    _announced.add(name)


_entries: dict = {}


def entry(dispatcher, *example_args, key=None):
    """The compiled entry point of ``dispatcher`` for exactly the types of ``example_args``.

    Calling it skips numba's per-call type dispatch, which costs more than the arithmetic here
    (typing a named tuple of gains from Python takes ~5 µs; the NN-ANFTSMC step itself ~0.5 µs).
    The caller must then pass arguments of those very types (our shells pass their own
    preallocated float64 arrays and named tuples, and float()/int() scalars). Under
    NUMBA_DISABLE_JIT the plain function.

    Finding the types costs ~1 ms (numba's typeof on nested tuples); ``key`` (anything
    hashable that fixes the argument types, e.g. the law class) caches the entry point."""
    if JIT_DISABLED or not hasattr(dispatcher, "compile"):
        return dispatcher
    if key is not None:
        ep = _entries.get((dispatcher, key))
        if ep is not None:
            return ep
    ep = dispatcher.compile(tuple(dispatcher.typeof_pyval(a) for a in example_args))
    if key is not None:
        _entries[(dispatcher, key)] = ep
    return ep


class Fast:
    """``dispatcher`` called through :func:`entry`, the entry point found on the first call from
    ``example()`` (lazily: importing the core compiles nothing)."""

    __slots__ = ("dispatcher", "example", "ep")

    def __init__(self, dispatcher, example):
        self.dispatcher, self.example, self.ep = dispatcher, example, None

    def __call__(self, *args):
        ep = self.ep
        if ep is None:
            ep = self.ep = entry(self.dispatcher, *self.example())
        return ep(*args)

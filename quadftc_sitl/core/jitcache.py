"""Where the flight core's compiled code is cached, without importing numba (``core/jit.py``
explains the keying). ``quadftc run``'s driver asks :func:`cache_is_warm` before it starts any
node: a cold cache is compiled once in the driver, with progress; a warm one costs nothing."""
from __future__ import annotations

import hashlib
import os
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parents[1]


def source_hash() -> str:
    """A hash of every source file compiled code comes from (those with ``@njit``)."""
    h = hashlib.sha1()
    for sub in ("core", "controllers"):
        for p in sorted((_PACKAGE / sub).glob("*.py")):
            text = p.read_bytes()
            if b"@njit" in text:
                h.update(p.name.encode())
                h.update(text)
    return h.hexdigest()[:16]


def cache_dir() -> str:
    name = f"numba-{source_hash()}"
    user = os.environ.get("NUMBA_CACHE_DIR")
    if user:
        return os.path.join(user, "quadftc_sitl", name)
    local = _PACKAGE / "__pycache__"
    try:
        local.mkdir(exist_ok=True)
        if os.access(local, os.W_OK):
            return str(local / name)
    except OSError:
        pass
    return os.path.join(os.path.expanduser("~"), ".cache", "quadftc_sitl", name)


def cache_is_warm() -> bool:
    """True if this source's cache directory holds compiled code (numba's ``*.nbi`` indexes)."""
    d = Path(cache_dir())
    return d.is_dir() and any(d.rglob("*.nbi"))   # numba keeps them a level down (core_<hash>/)

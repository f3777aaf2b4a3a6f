"""The compiled evaluation of a reference (``reference.py`` holds the data): X_d, X_d', X_d''
of a sum of sines, for the flight loops."""
from __future__ import annotations

import math

from .jit import njit


@njit
def reference_into(offsets, sines, t, out):
    """out = (Xd, Xd', Xd'') at ``t``: out[k], out[3 + k], out[6 + k] for axis k."""
    for k in range(3):
        out[k] = offsets[k]
        out[3 + k] = 0.0
        out[6 + k] = 0.0
    for i in range(sines.shape[0]):
        k = int(sines[i, 0])
        amp, w = sines[i, 1], 2 * math.pi * sines[i, 2]
        a = w * t + sines[i, 3]
        sa, ca = math.sin(a), math.cos(a)
        out[k] += amp * sa
        out[3 + k] += amp * w * ca
        out[6 + k] -= amp * w * w * sa

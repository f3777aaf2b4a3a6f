"""MAVLink's frame CRC for the recorder's fast decoder (``recording/fastdecode.py``), the C one
pymavlink uses. (The sim link's two per-step messages are framed in compiled code,
``core/wire.py`` ``crc_x25``, which tests/test_link_fastmav.py checks against pymavlink.)"""
from __future__ import annotations

from typing import Any

__all__ = ["crc16"]

try:
    from fastcrc.crc16 import mcrf4xx as crc16  # what pymavlink uses when it is there
except ImportError:  # pragma: no cover - fastcrc comes with pymavlink
    from pymavlink.generator.mavcrc import x25crc as _x25

    def crc16(data: Any, initial: int | None = None) -> int:
        """MAVLink's CRC-16/MCRF4XX of ``data``, continuing from ``initial``."""
        c = _x25()
        if initial is not None:
            c.crc = initial
        c.accumulate(bytes(data))
        return c.crc

"""The recording tap's int64 state, word by word: one layout for the compiled writers
(``core.wire``: ``record_into``, ``frame_into``) and for the processes that read a tap state
without loading numba (``quadftc run``'s driver maps the vehicle's, ``link.transport``).

The block's fill at T_POS, records that did not fit at T_OVERFLOW, the latest sim time of a
frame seen at T_SIM (the run driver's clock: its progress and its own records' times), then a
frame counter per (link, direction) from T_COUNTS."""
T_POS, T_OVERFLOW, T_SIM, T_COUNTS = 0, 1, 2, 3


def tap_state_words(n_links: int) -> int:
    """The state's length for ``n_links`` links (two directions each)."""
    return T_COUNTS + 2 * n_links

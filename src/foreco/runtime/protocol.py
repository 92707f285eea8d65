"""Versioned wire protocol: one joint command per UDP datagram, optionally HMAC-authenticated.

Layout, little-endian: a 24-byte header ``magic b"FR" | version u8 | flags u8 | joint count d
u8 | forecast steps k u8 | reserved u16 | seq u64 | sent_ns u64``, then d joint float64s, one
gripper float64, k*d forecast float64s and, iff flags bit1, a 32-byte HMAC-SHA256 tag over every
byte before it. ``docs/protocol.md`` has the table, the rules, the threat model and a hexdump.

:func:`encode` builds a datagram from a :class:`Command`; :class:`Decoder` turns datagrams back
into commands. ``Decoder.decode`` is the hot path: it never raises on bad input, it returns
``None`` and counts the reason in ``Decoder.rejections`` (names in :data:`REJECTION_REASONS`).
:class:`ReplayGuard` is the anti-replay window, advanced only by fully valid packets.

>>> import numpy as np
>>> key = bytes(range(32))
>>> wire = encode(Command(seq=7, sent_ns=1, joints=np.zeros(6), gripper=0.0), key=key)
>>> decoder = Decoder(6, key=key)
>>> decoder.decode(wire).seq, decoder.decode(wire), decoder.rejections["replayed"]
(7, None, 1)
"""

from __future__ import annotations

# one definition each: the sending side in wire, the receiving side in decoder
from foreco.runtime.decoder import ACCEPT, RESTART, Decoder, ReplayGuard  # noqa: F401
from foreco.runtime.wire import (DEFAULT_MAX_LATENESS_S, DEFAULT_WINDOW, FLAG_FORECAST,  # noqa: F401
                                 FLAG_TAG, HEADER, HEADER_SIZE, MAGIC, MAX_DATAGRAM_SIZE,
                                 MAX_FORECAST_STEPS, MAX_JOINTS, MAX_KEY_SIZE, MIN_KEY_SIZE,
                                 REJECTION_REASONS, SAFE_UDP_PAYLOAD, TAG_SIZE, VALUE_SIZE,
                                 VERSION, Command, _hmac_sha256_pads, datagram_size,
                                 encode, load_key, peek)

__all__ = [
    "Command", "DEFAULT_MAX_LATENESS_S", "DEFAULT_WINDOW", "Decoder", "FLAG_FORECAST", "FLAG_TAG",
    "HEADER_SIZE", "MAGIC", "MAX_DATAGRAM_SIZE", "MAX_FORECAST_STEPS", "MAX_JOINTS",
    "MIN_KEY_SIZE", "REJECTION_REASONS", "ReplayGuard", "SAFE_UDP_PAYLOAD", "TAG_SIZE", "VERSION",
    "datagram_size", "encode", "load_key", "peek",
]

"""J1939 identifiers, vectorised: priority, data pages, PDU format and specific, PGN, addresses.

A 29-bit J1939 identifier (J1939-21, section 5.2) is laid out as::

    bits 26-28 priority | 25 extended data page (EDP) | 24 data page (DP)
    bits 16-23 PDU format (PF) | bits 8-15 PDU specific (PS) | bits 0-7 source address (SA)

PF < 240 is PDU1: PS is the destination address and the PGN is ``EDP<<17 | DP<<16 | PF<<8``.
PF >= 240 is PDU2: the message is broadcast (destination 255) and the PGN is
``EDP<<17 | DP<<16 | PF<<8 | PS``. Every function here works on whole arrays of identifiers
at once (no Python loop per frame); the scalar helpers are for single ids (DBC messages).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from jaxtyping import Bool, UInt8, UInt32

__all__ = [
    "GLOBAL_ADDRESS",
    "PGN_TP_CM",
    "PGN_TP_DT",
    "J1939Ids",
    "make_id",
    "parse_ids",
    "pgn_array",
    "pgn_of_id",
]

#: Destination address of a broadcast (PDU2 messages and BAM transfers).
GLOBAL_ADDRESS = 255
#: Transport protocol connection management (TP.CM) and data transfer (TP.DT), J1939-21.
PGN_TP_CM = 60416  # 0xEC00
PGN_TP_DT = 60160  # 0xEB00
#: PGNs are 18 bits wide (EDP, DP, PF, PS).
PGN_BITS = 18


@dataclass(frozen=True, eq=False)
class J1939Ids:
    """The fields of n 29-bit identifiers, one array each."""

    priority: UInt8[np.ndarray, " n"]
    edp: UInt8[np.ndarray, " n"]
    dp: UInt8[np.ndarray, " n"]
    pf: UInt8[np.ndarray, " n"]
    ps: UInt8[np.ndarray, " n"]
    source_address: UInt8[np.ndarray, " n"]
    destination_address: UInt8[np.ndarray, " n"]  # PS for PDU1, 255 (global) for PDU2
    is_pdu1: Bool[np.ndarray, " n"]
    pgn: UInt32[np.ndarray, " n"]


def parse_ids(arbitration_id: UInt32[np.ndarray, " n"]) -> J1939Ids:
    """Split 29-bit identifiers into their J1939 fields (J1939-21 section 5.2), vectorised."""
    can_id = np.asarray(arbitration_id, dtype=np.uint32)
    pf = ((can_id >> 16) & 0xFF).astype(np.uint8)
    ps = ((can_id >> 8) & 0xFF).astype(np.uint8)
    is_pdu1 = pf < 240
    pgn = _pgn(can_id, is_pdu1)
    return J1939Ids(
        priority=((can_id >> 26) & 0x7).astype(np.uint8),
        edp=((can_id >> 25) & 0x1).astype(np.uint8),
        dp=((can_id >> 24) & 0x1).astype(np.uint8),
        pf=pf,
        ps=ps,
        source_address=(can_id & 0xFF).astype(np.uint8),
        destination_address=np.where(is_pdu1, ps, np.uint8(GLOBAL_ADDRESS)).astype(np.uint8),
        is_pdu1=is_pdu1,
        pgn=pgn,
    )


def _pgn(can_id: UInt32[np.ndarray, " n"], is_pdu1: Bool[np.ndarray, " n"]) -> UInt32[np.ndarray, " n"]:
    # PDU1: the PS byte is an address, not part of the PGN.
    pgn = (can_id >> 8) & np.uint32(0x3FFFF)
    return np.where(is_pdu1, pgn & np.uint32(0x3FF00), pgn).astype(np.uint32)


def pgn_array(arbitration_id: UInt32[np.ndarray, " n"]) -> UInt32[np.ndarray, " n"]:
    """PGNs only (cheaper than :func:`parse_ids` when nothing else is needed)."""
    can_id = np.asarray(arbitration_id, dtype=np.uint32)
    return _pgn(can_id, ((can_id >> 16) & 0xFF) < 240)


def pgn_of_id(can_id: int) -> int:
    """PGN of one 29-bit identifier."""
    pf = (can_id >> 16) & 0xFF
    pgn = (can_id >> 8) & 0x3FFFF
    return pgn & 0x3FF00 if pf < 240 else pgn


def make_id(pgn: int, source_address: int, *, priority: int = 6, destination_address: int = GLOBAL_ADDRESS) -> int:
    """The 29-bit identifier of a message (for writing logs and tests); PDU1 PGNs take a destination."""
    if not 0 <= pgn < (1 << PGN_BITS):
        raise ValueError(f"PGN {pgn} is outside 0..{(1 << PGN_BITS) - 1}")
    if not (0 <= source_address <= 255 and 0 <= destination_address <= 255 and 0 <= priority <= 7):
        raise ValueError("source/destination address must be 0..255 and priority 0..7")
    pf = (pgn >> 8) & 0xFF
    if pf < 240:
        if pgn & 0xFF:
            raise ValueError(f"PGN {pgn} is PDU1 (PF {pf} < 240): its low byte must be 0")
        pgn = pgn | destination_address
    return (priority << 26) | (pgn << 8) | source_address

"""J1939 identifiers, vectorised: priority, data pages, PDU format and specific, PGN, addresses.

A 29-bit J1939 identifier (J1939-21, section 5.2) is laid out as::

    bits 26-28 priority | 25 extended data page (EDP) | 24 data page (DP)
    bits 16-23 PDU format (PF) | bits 8-15 PDU specific (PS) | bits 0-7 source address (SA)

PF < 240 is PDU1: PS is the destination address and the PGN is ``EDP<<17 | DP<<16 | PF<<8``.
PF >= 240 is PDU2: the message is broadcast (destination 255) and the PGN is
``EDP<<17 | DP<<16 | PF<<8 | PS``. Every function here works on whole arrays of identifiers
at once (no Python loop per frame); the scalar helpers are for single ids (DBC messages).

The SPN and PGN numbers jaxcvt uses are named here, once (docs/can.md, "Signals", lists them with
their positions); this module imports neither JAX nor pandas, so any part of jaxcvt may use it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from jaxtyping import Bool, UInt8, UInt32

__all__ = [
    "GLOBAL_ADDRESS",
    "PGN_BITS",
    "PGN_CCVS1",
    "PGN_CM3",
    "PGN_EC1",
    "PGN_EEC1",
    "PGN_EEC2",
    "PGN_EEC3",
    "PGN_EFP",
    "PGN_ET1",
    "PGN_ETC1",
    "PGN_FWD",
    "PGN_GBSD",
    "PGN_LFE1",
    "PGN_PTODE",
    "PGN_TCI",
    "PGN_TP_CM",
    "PGN_TP_DT",
    "PGN_VDS",
    "PGN_VP",
    "PGN_WBSD",
    "SPN_ACTUAL_ENGINE_PERCENT_TORQUE",
    "SPN_ACTUAL_ENGINE_PERCENT_TORQUE_FRACTION",
    "SPN_AT_LEAST_ONE_PTO_ENGAGED",
    "SPN_COMPASS_BEARING",
    "SPN_ENGINE_FUEL_RATE",
    "SPN_ENGINE_PERCENT_LOAD",
    "SPN_ENGINE_REFERENCE_TORQUE",
    "SPN_ENGINE_SPEED",
    "SPN_ESTIMATED_PARASITIC_LOSSES",
    "SPN_FRONT_WHEEL_DRIVE_ACTUATOR_STATUS",
    "SPN_FUEL_TEMPERATURE",
    "SPN_FUEL_TEMPERATURE_HIGH_RESOLUTION",
    "SPN_GROUND_BASED_MACHINE_SPEED",
    "SPN_LATITUDE",
    "SPN_LONGITUDE",
    "SPN_NAVIGATION_BASED_VEHICLE_SPEED",
    "SPN_NOMINAL_FRICTION_PERCENT_TORQUE",
    "SPN_TRANSFER_CASE_SELECTOR",
    "SPN_TRANSFER_CASE_STATUS",
    "SPN_TRANSMISSION_OUTPUT_SHAFT_SPEED",
    "SPN_WHEEL_BASED_MACHINE_SPEED",
    "SPN_WHEEL_BASED_VEHICLE_SPEED",
    "J1939Ids",
    "make_id",
    "make_ids",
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

# ---- message PGNs (J1939-71; ISOBUS ISO 11783-7 for WBSD/GBSD) ----
#: Electronic Engine Controller 1: engine speed, actual percent torque (0xF004).
PGN_EEC1 = 61444
#: Electronic Transmission Controller 1: output shaft speed (0xF002).
PGN_ETC1 = 61442
#: Electronic Engine Controller 3: nominal friction percent torque (0xFEDF).
PGN_EEC3 = 65247
#: Engine Configuration 1: reference torque; longer than 8 bytes, by transport protocol (0xFEE3).
PGN_EC1 = 65251
#: Fuel Economy (Liquid): engine fuel rate (0xFEF2).
PGN_LFE1 = 65266
#: Engine Temperature 1: coolant, fuel and oil temperatures (0xFEEE).
PGN_ET1 = 65262
#: The message of the high-resolution fuel temperature SPN 5540 (0xFCE4).
PGN_EFP = 64740
#: Cruise Control / Vehicle Speed 1: wheel-based vehicle speed (0xFEF1).
PGN_CCVS1 = 65265
#: ISOBUS wheel-based speed and distance (0xFE48).
PGN_WBSD = 65096
#: ISOBUS ground-based speed and distance (0xFE49).
PGN_GBSD = 65097
#: Vehicle Direction/Speed: compass bearing, navigation-based speed (0xFEE8).
PGN_VDS = 65256
#: Cab Message 3: transfer case selector (0xFDD4).
PGN_CM3 = 64980
#: PTO Drive Engagement: at least one PTO engaged (0xFDA4).
PGN_PTODE = 64932
#: Transfer Case Information: transfer case status SPN 3645 (0xFD83).
PGN_TCI = 64899
#: Front Wheel Drive Status: front-wheel-drive actuator status SPN 2612 (0xFDDF).
PGN_FWD = 64991
#: Electronic Engine Controller 2: engine percent load at current speed (0xF003).
PGN_EEC2 = 61443
#: Vehicle Position: latitude and longitude (0xFEF3).
PGN_VP = 65267

# ---- SPNs (J1939-71 suspect parameter numbers) ----
#: Engine speed (EEC1), the seed's omega_ICE.
SPN_ENGINE_SPEED = 190
#: Actual engine percent torque (EEC1), the seed's T_%ICE (Eq. 1), 1 % steps.
SPN_ACTUAL_ENGINE_PERCENT_TORQUE = 513
#: Its fractional part (EEC1), 0.125 % steps.
SPN_ACTUAL_ENGINE_PERCENT_TORQUE_FRACTION = 4154
#: Nominal friction percent torque (EEC3), the seed's T_%f (the seed writes "SPN 513, PGN 5398": a typo).
SPN_NOMINAL_FRICTION_PERCENT_TORQUE = 514
#: Estimated engine parasitic losses percent torque (EEC3); raw 0xFB: included in SPN 514.
SPN_ESTIMATED_PARASITIC_LOSSES = 2978
#: Engine reference torque (EC1), the seed's T_r,ICE.
SPN_ENGINE_REFERENCE_TORQUE = 544
#: Engine fuel rate (LFE1).
SPN_ENGINE_FUEL_RATE = 183
#: Engine fuel temperature, high resolution (PGN 64740), the seed's theta_f.
SPN_FUEL_TEMPERATURE_HIGH_RESOLUTION = 5540
#: Engine fuel temperature 1 (ET1), the fallback of SPN 5540.
SPN_FUEL_TEMPERATURE = 174
#: Transmission output shaft speed (ETC1), the seed's omega_pin.
SPN_TRANSMISSION_OUTPUT_SHAFT_SPEED = 191
#: Wheel-based vehicle speed (CCVS1), the seed's V_th (the seed's "PGN 65229" is a typo).
SPN_WHEEL_BASED_VEHICLE_SPEED = 84
#: ISOBUS wheel-based machine speed (WBSD), an alternative V_th.
SPN_WHEEL_BASED_MACHINE_SPEED = 1862
#: ISOBUS ground-based machine speed (GBSD), a source of V_grd.
SPN_GROUND_BASED_MACHINE_SPEED = 1859
#: Navigation-based vehicle speed (VDS), a source of V_grd.
SPN_NAVIGATION_BASED_VEHICLE_SPEED = 517
#: Compass bearing (VDS), degrees.
SPN_COMPASS_BEARING = 165
#: Transfer case selector (CM3), the seed's delta: 0 2WD high, 1 4WD high, 2 neutral, 3 2WD low, 4 4WD low.
SPN_TRANSFER_CASE_SELECTOR = 2796
#: Transfer case status (PGN 64899), an alternative 4WD signal (docs/can.md, "Signals").
SPN_TRANSFER_CASE_STATUS = 3645
#: Front-wheel-drive actuator status (PGN 64991), an alternative 4WD signal (docs/can.md, "Signals").
SPN_FRONT_WHEEL_DRIVE_ACTUATOR_STATUS = 2612
#: At least one PTO engaged (PTODE): 0 none, 1 engaged.
SPN_AT_LEAST_ONE_PTO_ENGAGED = 3948
#: Engine percent load at current speed (EEC2): torque as a share of the most available at that speed.
SPN_ENGINE_PERCENT_LOAD = 92
#: Latitude and longitude (VP), degrees; a decoded table's GNSS position is filed under them.
SPN_LATITUDE = 584
SPN_LONGITUDE = 585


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


def make_ids(
    pgn: UInt32[np.ndarray, " n"],
    source_address: UInt32[np.ndarray, " n"],
    priority: UInt32[np.ndarray, " n"],
    destination_address: UInt32[np.ndarray, " n"],
) -> UInt32[np.ndarray, " n"]:
    """29-bit identifiers from their fields, vectorised (the inverse of :func:`parse_ids`): a PDU1 PGN's
    PS byte is the destination, a PDU2 PGN's its group extension (the destination is not sent)."""
    pgn = np.asarray(pgn, np.uint32)
    pf = (pgn >> 8) & 0xFF
    ps = np.where(pf < 240, np.asarray(destination_address, np.uint32), pgn & 0xFF)
    return (
        (np.asarray(priority, np.uint32) << 26)
        | ((pgn >> 16) & 0x3) << 24
        | (pf << 16)
        | (ps << 8)
        | np.asarray(source_address, np.uint32)
    ).astype(np.uint32)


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

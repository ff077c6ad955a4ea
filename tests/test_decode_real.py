"""Decoding the real logs in ../shared/data/can against an independent per-frame cantools decode.

The reference is python-can's LogReader (MF4) or the J1939-CSV reader's frames (python-can has no
reader for that CSV) plus cantools ``Message.decode`` of every single frame with the shipped DBC;
the J1939-71 not-available rules are applied to cantools' *raw* values independently of jaxcvt's
code. The EC1 reference torque comes from BAM transfers, the RTS/CTS transfer of the John Deere
file and the 28-byte EC1.
"""

from __future__ import annotations

import functools
from pathlib import Path

import can
import cantools
import numpy as np
import pytest

from jaxcvt import units
from jaxcvt.can.dbc import DEFAULT_DBC_PATH
from jaxcvt.can.decode import decode_frames, decode_log
from jaxcvt.can.frames import FrameTable
from jaxcvt.can.readers import read_log

LOGS = [
    "css-idle-engine-100hz.MF4",
    "css-engine-off-ec1-28byte.MF4",
    "css-asammdf-basics.MF4",
    "jd5055e-highRPM2.csv",
]
# SPN -> (message, signal, unit in the DBC)
CHECKED = {
    190: ("EEC1", "EngSpeed", "rpm"),
    513: ("EEC1", "ActualEngPercentTorque", "%"),
    514: ("EEC3", "NominalFrictionPercentTorque", "%"),
    84: ("CCVS1", "WheelBasedVehicleSpeed", "km/h"),
    183: ("LFE1", "EngFuelRate", "l/h"),
}
_SI_KEY = {"rpm": "rpm", "km/h": "km/h", "l/h": "l/h", "%": None}


def _pgn(can_id: int) -> int:
    pf = (can_id >> 16) & 0xFF
    p = (can_id >> 8) & 0x3FFFF
    return p & 0x3FF00 if pf < 240 else p


@functools.cache
def _reference_messages(path: Path) -> list[tuple[float, int, bytes]]:
    """(time, id, data) of every extended data frame, read by python-can where it can read the file."""
    if path.suffix.lower() == ".mf4":
        return [
            (m.timestamp, m.arbitration_id, bytes(m.data))
            for m in can.LogReader(str(path))
            if m.is_extended_id and not m.is_error_frame and not m.is_remote_frame
        ]
    ft = read_log(path)
    keep = ft.is_extended & ~ft.is_error & ~ft.is_remote
    return [
        (float(t), int(i), bytes(d[:n]))
        for t, i, d, n in zip(ft.timestamp[keep], ft.arbitration_id[keep], ft.data[keep], ft.length[keep], strict=True)
    ]


def _cantools_reference(msgs: list[tuple[float, int, bytes]], spn: int) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Per source address: (time, value in SI, NaN where raw is J1939 not-available/error)."""
    db = cantools.database.load_file(str(DEFAULT_DBC_PATH))
    name, sig_name, unit = CHECKED[spn]
    msg = db.get_message_by_name(name)
    sig = msg.get_signal_by_name(sig_name)
    pgn = _pgn(msg.frame_id)
    out: dict[int, tuple[list[float], list[float]]] = {}
    for t, can_id, data in msgs:
        if _pgn(can_id) != pgn:
            continue
        raw = msg.decode(data, decode_choices=False, scaling=False)[sig_name]
        phys = msg.decode(data, decode_choices=False, scaling=True)[sig_name]
        top = raw >> (sig.length - 8)  # 8- and 16-bit fields: the top byte decides (J1939-71)
        value = float("nan") if top >= 0xFB else float(phys)
        if spn == 513 and value == value:
            # SPN 4154 is SPN 513's fractional part (0.125 % steps; raw 8-15 not available)
            frac_raw = msg.decode(data, decode_choices=False, scaling=False)["ActlEngPrcntTorqueHighResolution"]
            if frac_raw <= 7:
                value += 0.125 * frac_raw
        key = _SI_KEY[unit]
        if key is not None:
            value = units.from_unit(value, key)
        ts, vs = out.setdefault(can_id & 0xFF, ([], []))
        ts.append(t)
        vs.append(value)
    return {sa: (np.array(ts), np.array(vs)) for sa, (ts, vs) in out.items()}


@pytest.fixture(scope="module")
def decoded(can_data: Path) -> dict[str, object]:
    return {name: decode_log(can_data / name) for name in LOGS}


@pytest.mark.parametrize("log", LOGS)
@pytest.mark.parametrize("spn", sorted(CHECKED))
def test_signals_equal_per_frame_cantools(can_data: Path, decoded: dict, log: str, spn: int) -> None:
    ref = _cantools_reference(_reference_messages(can_data / log), spn)
    dec = decoded[log]
    got_sources = dec.sources(spn)
    assert got_sources == sorted(ref), f"{log}: SPN {spn} sources {got_sources} != {sorted(ref)}"
    for sa, (t_ref, v_ref) in ref.items():
        s = dec.series[(spn, sa)]
        assert s.time.shape == t_ref.shape
        np.testing.assert_array_equal(s.time, t_ref)
        np.testing.assert_array_equal(s.value, v_ref)  # NaN positions and exact values
        assert dec.stats.nan_counts[(spn, sa)].total == int(np.isnan(v_ref).sum())


def test_some_signals_present_in_every_log(decoded: dict) -> None:
    # guards the parametrised test against comparing empty series only
    for log in LOGS:
        assert len(decoded[log].series[(190, 0)]) > 500, log
    for log in ("css-idle-engine-100hz.MF4", "jd5055e-highRPM2.csv"):
        omega_ice = decoded[log].series[(190, 0)].value
        assert np.nanmax(omega_ice) > np.nanmin(omega_ice) > 0.0 or log.startswith("jd"), log
    # the John Deere engine reaches about 1256 rpm (SOURCES.md)
    assert units.rad_s_to_rpm(np.nanmax(decoded["jd5055e-highRPM2.csv"].series[(190, 0)].value)) > 1200


def test_ec1_reference_torque_from_bam_39_bytes(decoded: dict) -> None:
    dec = decoded["css-idle-engine-100hz.MF4"]
    s = dec.get(544)
    assert s is not None and s.source_address == 0
    assert len(s) == dec.stats.tp_messages[(65251, 0)] > 10
    np.testing.assert_array_equal(s.value, np.full(len(s), 2386.0))
    assert dec.stats.tp.completed_bam == 152 and dec.stats.tp.timed_out == 0 and dec.stats.tp.aborted == 0


def test_ec1_reference_torque_28_byte_payload(decoded: dict) -> None:
    dec = decoded["css-engine-off-ec1-28byte.MF4"]
    s = dec.get(544)
    assert s is not None and len(s) == 13
    np.testing.assert_array_equal(s.value, np.full(13, 630.0))


def test_ec1_reference_torque_john_deere_bam_and_rts_cts(can_data: Path, decoded: dict) -> None:
    dec = decoded["jd5055e-highRPM2.csv"]
    st = dec.stats.tp
    assert st.completed_rts == 2 and st.completed_bam == 6 and st.eom_acks == 2
    s = dec.get(544)
    assert s is not None and len(s) == 8
    # the 34-byte EC1 carries 0x04 0x01 in bytes 20-21 in both kinds of transfer
    np.testing.assert_array_equal(s.value, np.full(8, 260.0))
    # The RTS/CTS transfer alone: the frames of the connection-mode session to address 6.
    ft = read_log(can_data / "jd5055e-highRPM2.csv")
    pf = (ft.arbitration_id >> 16) & 0xFF
    da = (ft.arbitration_id >> 8) & 0xFF
    sa = ft.arbitration_id & 0xFF
    conn = ((pf == 0xEC) | (pf == 0xEB)) & (((sa == 0) & (da == 6)) | ((sa == 6) & (da == 0)))
    rts_only = decode_frames(ft.take(conn))
    assert rts_only.stats.tp.completed_rts == 2 and rts_only.stats.tp.completed_bam == 0
    np.testing.assert_array_equal(rts_only.get(544).value, [260.0, 260.0])


def test_chunked_decoding_equals_whole(can_data: Path, decoded: dict) -> None:
    ft = read_log(can_data / "css-idle-engine-100hz.MF4")
    chunks: list[FrameTable] = list(ft.iter_chunks(997))  # TP sessions straddle chunk borders
    dec = decode_frames(chunks)
    whole = decoded["css-idle-engine-100hz.MF4"]
    assert dec.series.keys() == whole.series.keys()
    for k, s in whole.series.items():
        np.testing.assert_array_equal(dec.series[k].time, s.time)
        np.testing.assert_array_equal(dec.series[k].value, s.value)
    assert dec.stats.tp.as_dict() == whole.stats.tp.as_dict()


def _reference_all_signals(msgs: list[tuple[float, int, bytes]]) -> dict[tuple[int, int], list[float]]:
    """Every SPN of every 8-byte DBC message, per frame with cantools and the J1939-71 rules written out."""
    db = cantools.database.load_file(str(DEFAULT_DBC_PATH))
    by_pgn = {_pgn(m.frame_id): m for m in db.messages if m.length == 8}
    si = {"rpm": "rpm", "km/h": "km/h", "l/h": "l/h", "degC": "degC"}
    out: dict[tuple[int, int], list[float]] = {}
    for _, can_id, data in msgs:
        msg = by_pgn.get(_pgn(can_id))
        if msg is None:
            continue
        raw = msg.decode(data, decode_choices=False, scaling=False)
        for sig in msg.signals:
            r = raw[sig.name]
            n = sig.length
            value = float(r) * sig.scale + sig.offset
            missing = False
            if n % 8 == 0:
                top = r >> (n - 8)
                missing = top >= (0xFC if sig.spn == 2978 else 0xFB)
            elif n >= 2:
                named_state = (
                    sig.choices is not None and (2**n - 2) in sig.choices and "error" not in str(sig.choices[2**n - 2])
                )
                missing = r == 2**n - 1 or (r == 2**n - 2 and not named_state)
            in_range = sig.minimum - 1e-6 <= value <= sig.maximum + 1e-6 or (sig.spn == 2978 and r == 0xFB)
            v = float("nan") if missing or not in_range else value
            if sig.unit in si and v == v:
                v = units.from_unit(v, si[sig.unit])
            out.setdefault((sig.spn, can_id & 0xFF), []).append(v)
        # SPN 4154 is the fractional part of SPN 513 (J1939-71): the decoder reports their sum as SPN 513
        frac_key, coarse_key = (4154, can_id & 0xFF), (513, can_id & 0xFF)
        if sig_in(msg, 4154) and sig_in(msg, 513):
            frac, coarse = out[frac_key][-1], out[coarse_key][-1]
            if frac == frac and coarse == coarse:
                out[coarse_key][-1] = coarse + frac
    return out


def sig_in(msg: cantools.database.Message, spn: int) -> bool:
    return any(sig.spn == spn for sig in msg.signals)


@pytest.mark.parametrize("log", LOGS)
def test_every_single_frame_spn_equals_per_frame_reference(can_data: Path, decoded: dict, log: str) -> None:
    ref = _reference_all_signals(_reference_messages(can_data / log))
    dec = decoded[log]
    single = {k: s for k, s in dec.series.items() if s.pgn != 65251}
    assert sorted(single) == sorted(ref)
    for key, values in ref.items():
        np.testing.assert_array_equal(single[key].value, np.array(values), err_msg=f"{log}: SPN/SA {key}")

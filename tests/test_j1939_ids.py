"""J1939 identifier fields, vectorised, against a bit-by-bit reading of J1939-21 section 5.2."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from jaxcvt.can.j1939 import make_id, make_ids, parse_ids, pgn_array, pgn_of_id


def test_known_identifiers() -> None:
    ids = np.array([0x0CF00400, 0x18FEF147, 0x18EC0006, 0x1CEBFF00, 0x0CFE48F0, 0x19FEE300], dtype=np.uint32)
    f = parse_ids(ids)
    assert f.pgn.tolist() == [61444, 65265, 60416, 60160, 65096, 65536 + 65251]
    assert f.source_address.tolist() == [0, 0x47, 6, 0, 0xF0, 0]
    assert f.destination_address.tolist() == [255, 255, 0, 255, 255, 255]
    assert f.priority.tolist() == [3, 6, 6, 7, 3, 6]
    assert f.is_pdu1.tolist() == [False, False, True, True, False, False]
    assert f.dp.tolist() == [0, 0, 0, 0, 0, 1]
    assert f.pf.tolist() == [0xF0, 0xFE, 0xEC, 0xEB, 0xFE, 0xFE]


@given(st.lists(st.integers(0, (1 << 29) - 1), min_size=1, max_size=50))
def test_fields_match_bitwise_definition(raw: list[int]) -> None:
    f = parse_ids(np.array(raw, dtype=np.uint32))
    for i, can_id in enumerate(raw):
        pf = (can_id >> 16) & 0xFF
        ps = (can_id >> 8) & 0xFF
        edp, dp = (can_id >> 25) & 1, (can_id >> 24) & 1
        pgn = (edp << 17) | (dp << 16) | (pf << 8) | (ps if pf >= 240 else 0)
        assert f.pgn[i] == pgn == pgn_of_id(can_id)
        assert f.priority[i] == can_id >> 26
        assert f.edp[i] == edp and f.dp[i] == dp and f.pf[i] == pf and f.ps[i] == ps
        assert f.source_address[i] == can_id & 0xFF
        assert f.destination_address[i] == (ps if pf < 240 else 255)
    assert pgn_array(np.array(raw, dtype=np.uint32)).tolist() == f.pgn.tolist()


@given(st.integers(0, (1 << 18) - 1), st.integers(0, 255), st.integers(0, 255), st.integers(0, 7))
def test_make_id_round_trip(pgn: int, sa: int, da: int, prio: int) -> None:
    if ((pgn >> 8) & 0xFF) < 240 and pgn & 0xFF:
        with pytest.raises(ValueError, match="PDU1"):
            make_id(pgn, sa, priority=prio, destination_address=da)
        return
    can_id = make_id(pgn, sa, priority=prio, destination_address=da)
    f = parse_ids(np.array([can_id], dtype=np.uint32))
    assert f.pgn[0] == pgn and f.source_address[0] == sa and f.priority[0] == prio
    assert f.destination_address[0] == (da if f.is_pdu1[0] else 255)


@given(st.lists(st.integers(0, (1 << 29) - 1), min_size=1, max_size=50))
def test_make_ids_inverts_parse_ids(raw: list[int]) -> None:
    """Identifiers rebuilt from their fields are the identifiers (vectorised), as make_id builds each one."""
    ids = np.array(raw, dtype=np.uint32)
    f = parse_ids(ids)
    again = make_ids(f.pgn, f.source_address, f.priority, f.destination_address)
    assert again.dtype == np.uint32
    np.testing.assert_array_equal(again, ids)
    for i in range(len(raw)):
        one = make_id(int(f.pgn[i]), int(f.source_address[i]), priority=int(f.priority[i]),
                      destination_address=int(f.destination_address[i]))  # fmt: skip
        assert one == raw[i]

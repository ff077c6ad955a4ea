"""The columnar frame table every log reader produces.

One row per CAN frame; no Python object per frame. Columns:

=================  ===============  ==================================================
column             dtype            meaning
=================  ===============  ==================================================
``timestamp``      float64 (n,)     seconds (the log's own clock; absolute where the
                                    format says so)
``arbitration_id`` uint32 (n,)      11- or 29-bit identifier
``is_extended``    bool (n,)        29-bit identifier
``dlc``            uint8 (n,)       data length code as logged (CAN FD: 0-15)
``length``         uint8 (n,)       number of data bytes (= dlc for classic CAN)
``data``           uint8 (n, W)     payload bytes, zero-padded to W (8, or 64 with FD)
``channel``        int16 (n,)       logger channel (0-based where the format is 1-based
                                    is *not* shifted: the format's own number; -1 unknown)
``is_error``       bool (n,)        error frame
``is_remote``      bool (n,)        remote frame
``is_fd``          bool (n,)        CAN FD frame
``is_rx``          bool (n,)        received (True) or transmitted by the logger
=================  ===============  ==================================================
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, fields

import numpy as np
from jaxtyping import Bool, Float64, Int16, UInt8, UInt32

__all__ = ["FD_DLC_TO_LENGTH", "FD_LENGTH_TO_DLC", "FRAME_COLUMNS", "FrameTable"]

#: CAN FD data length code -> number of data bytes (ISO 11898-1: DLC 9-15 mean 12-64 bytes).
FD_DLC_TO_LENGTH = np.array([0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64], dtype=np.int64)
#: Number of data bytes (0-64) -> CAN FD DLC code; -1 where no DLC gives that length.
FD_LENGTH_TO_DLC = np.full(65, -1, dtype=np.int64)
FD_LENGTH_TO_DLC[FD_DLC_TO_LENGTH] = np.arange(16)
FD_LENGTH_TO_DLC.flags.writeable = False
FD_DLC_TO_LENGTH.flags.writeable = False

FRAME_COLUMNS = (
    "timestamp",
    "arbitration_id",
    "is_extended",
    "dlc",
    "length",
    "data",
    "channel",
    "is_error",
    "is_remote",
    "is_fd",
    "is_rx",
)

_DTYPES = {
    "timestamp": np.float64,
    "arbitration_id": np.uint32,
    "is_extended": np.bool_,
    "dlc": np.uint8,
    "length": np.uint8,
    "data": np.uint8,
    "channel": np.int16,
    "is_error": np.bool_,
    "is_remote": np.bool_,
    "is_fd": np.bool_,
    "is_rx": np.bool_,
}


@dataclass(frozen=True, eq=False)
class FrameTable:
    """A batch of CAN frames in columns (see the module docstring)."""

    timestamp: Float64[np.ndarray, " n"]
    arbitration_id: UInt32[np.ndarray, " n"]
    is_extended: Bool[np.ndarray, " n"]
    dlc: UInt8[np.ndarray, " n"]
    length: UInt8[np.ndarray, " n"]
    data: UInt8[np.ndarray, "n width"]
    channel: Int16[np.ndarray, " n"]
    is_error: Bool[np.ndarray, " n"]
    is_remote: Bool[np.ndarray, " n"]
    is_fd: Bool[np.ndarray, " n"]
    is_rx: Bool[np.ndarray, " n"]

    def __post_init__(self) -> None:
        n = self.timestamp.shape[0]
        for f in fields(self):
            a = getattr(self, f.name)
            if a.dtype != _DTYPES[f.name]:
                raise TypeError(f"FrameTable.{f.name}: dtype {a.dtype}, expected {np.dtype(_DTYPES[f.name])}")
            if a.shape[0] != n:
                raise ValueError(f"FrameTable.{f.name}: {a.shape[0]} rows, expected {n}")
        if self.data.ndim != 2:
            raise ValueError(f"FrameTable.data must be 2-D (n, width), got shape {self.data.shape}")

    def __len__(self) -> int:
        return int(self.timestamp.shape[0])

    @property
    def width(self) -> int:
        return int(self.data.shape[1])

    @classmethod
    def empty(cls, width: int = 8) -> FrameTable:
        return cls(
            **{name: np.zeros((0, width) if name == "data" else 0, dtype=_DTYPES[name]) for name in FRAME_COLUMNS}
        )

    @classmethod
    def data_frames(
        cls,
        *,
        timestamp: np.ndarray,
        arbitration_id: np.ndarray,
        is_extended: np.ndarray,
        dlc: np.ndarray,
        length: np.ndarray,
        data: np.ndarray,
        channel: np.ndarray,
        is_rx: np.ndarray,
    ) -> FrameTable:
        """Classic data frames (no error, remote or FD frame), each column in its dtype: what a reader's
        fixed-layout path yields."""
        n = len(timestamp)
        return cls(
            timestamp=np.asarray(timestamp, np.float64),
            arbitration_id=np.asarray(arbitration_id, np.uint32),
            is_extended=np.asarray(is_extended, np.bool_),
            dlc=np.asarray(dlc, np.uint8),
            length=np.asarray(length, np.uint8),
            data=np.asarray(data, np.uint8),
            channel=np.asarray(channel, np.int16),
            is_error=np.zeros(n, np.bool_),
            is_remote=np.zeros(n, np.bool_),
            is_fd=np.zeros(n, np.bool_),
            is_rx=np.asarray(is_rx, np.bool_),
        )

    @classmethod
    def from_columns(cls, width: int | None = None, **columns: Sequence | np.ndarray) -> FrameTable:
        """Build from column arrays; missing flag columns default (False, channel -1, is_rx True, length = dlc)."""
        n = len(columns["timestamp"])
        data = np.asarray(columns.get("data", np.zeros((n, width or 8))), dtype=np.uint8)
        if data.ndim != 2:
            data = data.reshape(n, -1)
        if width is not None and data.shape[1] != width:
            padded = np.zeros((n, width), dtype=np.uint8)
            w = min(width, data.shape[1])
            padded[:, :w] = data[:, :w]
            data = padded
        dlc = np.asarray(columns.get("dlc", np.full(n, data.shape[1])), dtype=np.uint8)
        defaults = {
            "is_extended": np.ones(n, bool),
            "length": dlc,
            "channel": np.full(n, -1, np.int16),
            "is_error": np.zeros(n, bool),
            "is_remote": np.zeros(n, bool),
            "is_fd": np.zeros(n, bool),
            "is_rx": np.ones(n, bool),
        }
        out = {}
        for name in FRAME_COLUMNS:
            if name == "data":
                out[name] = data
            elif name == "dlc":
                out[name] = dlc
            elif name in columns:
                out[name] = np.asarray(columns[name], dtype=_DTYPES[name])
            else:
                out[name] = np.asarray(defaults[name], dtype=_DTYPES[name])
        return cls(**out)

    @classmethod
    def concat(cls, tables: Iterable[FrameTable]) -> FrameTable:
        """Join tables (the data width becomes the widest)."""
        tables = [t for t in tables if len(t)] or [cls.empty()]
        width = max(t.width for t in tables)
        cols = {}
        for name in FRAME_COLUMNS:
            if name == "data":
                parts = []
                for t in tables:
                    d = t.data
                    if d.shape[1] < width:
                        d = np.pad(d, ((0, 0), (0, width - d.shape[1])))
                    parts.append(d)
                cols[name] = np.concatenate(parts, axis=0)
            else:
                cols[name] = np.concatenate([getattr(t, name) for t in tables])
        return cls(**cols)

    def take(self, index: np.ndarray | slice) -> FrameTable:
        """Rows selected by a boolean mask, an index array or a slice."""
        return FrameTable(**{name: getattr(self, name)[index] for name in FRAME_COLUMNS})

    def iter_chunks(self, size: int) -> Iterator[FrameTable]:
        for start in range(0, len(self), size):
            yield self.take(slice(start, start + size))

    def equals(self, other: FrameTable) -> bool:
        """Same frames, same order, same bytes (data compared over each frame's length)."""
        if len(self) != len(other):
            return False
        for name in FRAME_COLUMNS:
            if name == "data":
                w = min(self.width, other.width)
                a, b = self.data[:, :w], other.data[:, :w]
                mask = np.arange(w)[None, :] < self.length[:, None]
                if not np.array_equal(np.where(mask, a, 0), np.where(mask, b, 0)):
                    return False
            elif not np.array_equal(getattr(self, name), getattr(other, name)):
                return False
        return True

"""Frames in, drawbar rows out: the streaming twin of ``jaxcvt drawbar --causal``.

:class:`LiveEstimator` decodes each batch with the incremental :class:`~jaxcvt.can.decode.Decoder`
(J1939 transport-protocol state carried across batches), pushes the new samples into the
:class:`~jaxcvt.prep.CausalPreprocessor` that the offline causal run uses (causal 1 Hz Butterworth
with carried state), pulls the 100 Hz rows that are complete and estimates drawbar force, slip and
SFC per row through :class:`jaxcvt.pipeline.PipelineStream` (seed Eqs. 5-7, 15-16), the chunk
interface of the one pipeline the offline commands use.

Why the live rows equal the offline causal rows: the preprocessor is fed the same samples and
pulled only up to the newest engine-speed sample (the offline run pulls once, up to the last
one), so every pull sees everything at or before its time. The offline run picks its sources
(``-1`` in ``[can]``: the busiest source) and the pinion-speed source (``auto``: ETC1 if the log
has it) from the whole log; the live estimator makes the same choice with the same code
(:func:`jaxcvt.prep.resolve_sources`) over the first ``settle_s`` seconds after the first engine-speed
sample (:class:`SettlingWindow`), holding those samples back until then (nothing is lost, the
first rows come ``settle_s`` late once).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import jax.numpy as jnp
import numpy as np
import pandas as pd

from jaxcvt.can.decode import Decoder
from jaxcvt.can.frames import FrameTable
from jaxcvt.can.j1939 import SPN_ENGINE_SPEED
from jaxcvt.config import Params
from jaxcvt.errors import CanDecodeError, ConfigError
from jaxcvt.estimate import DrawbarConstants, InverseTable
from jaxcvt.live.catalog import DEFAULT_SETTLE_S
from jaxcvt.live.output import LIVE_COLUMNS
from jaxcvt.pipeline import MAX_BUCKET, MIN_BUCKET, Pipeline, PipelineStream, bucket, pad_columns
from jaxcvt.prep import PREP_COLUMNS, CausalPreprocessor, Columns, resolve_sources
from jaxcvt.prep.columns import n_rows, to_frame

__all__ = [
    "MAX_BUCKET",
    "MIN_BUCKET",
    "LiveEstimator",
    "SettlingWindow",
    "bucket",
    "empty_rows",
    "pad_columns",
]

Decoded = dict[tuple[int, int], tuple[np.ndarray, np.ndarray]]


def empty_rows() -> Columns:
    """No rows, with the live columns."""
    return {c: np.zeros(0) for c in LIVE_COLUMNS}


@dataclass
class WindowSeries:
    """A decoded signal collected during the settling window (what :func:`jaxcvt.prep.resolve_sources` reads)."""

    spn: int
    source_address: int
    name: str
    time: np.ndarray
    value: np.ndarray


@dataclass
class SettlingWindow:
    """The decoded samples held back until the sources are chosen, and the engine speed's first sample.

    ``series`` has the shape of a decoded log (``(spn, sa) -> WindowSeries``), which is what the
    offline source choice reads.
    """

    engine_source: int
    settle_s: float
    series: dict[tuple[int, int], WindowSeries] = field(default_factory=dict)
    engine_key: tuple[int, int] | None = None
    t_engine0: float = math.nan

    def add(self, new: Decoded) -> None:
        """Keep the batch's samples; note the engine speed's first finite sample."""
        for key, (t, v) in new.items():
            s = self.series.get(key)
            if s is None:
                self.series[key] = WindowSeries(key[0], key[1], f"SPN {key[0]}", t, v)
            else:
                s.time = np.concatenate([s.time, t])
                s.value = np.concatenate([s.value, v])
        if self.engine_key is None:
            sa = self.engine_source
            for (spn, src), (t, v) in new.items():
                if spn == SPN_ENGINE_SPEED and (sa < 0 or src == sa):
                    fin = np.isfinite(v)
                    if fin.any():
                        self.engine_key = (spn, src)
                        self.t_engine0 = float(t[fin][0])
                        break

    def closes_at(self, t_end: float) -> bool:
        """True once the log time ``t_end`` is ``settle_s`` past the first engine-speed sample."""
        return self.engine_key is not None and t_end >= self.t_engine0 + self.settle_s

    def engine_sources_seen(self) -> list[int]:
        """Source addresses that sent engine speed (for the note when none is the configured one)."""
        return sorted({k[1] for k in self.series if k[0] == SPN_ENGINE_SPEED})

    def compact(self, t_end: float, keep_s: float) -> None:
        """Waiting without engine speed: keep only what later rows can use (the last sample before, all after)."""
        for s in self.series.values():
            if s.time.size > 1 and s.time[0] < t_end - 2 * keep_s:
                i0 = max(0, int(np.searchsorted(s.time, t_end - keep_s, side="left")) - 1)
                s.time, s.value = s.time[i0:], s.value[i0:]

    def sort(self) -> None:
        """Each series in time order (a source's frames can arrive out of order across batches)."""
        for s in self.series.values():
            if s.time.size > 1 and np.any(np.diff(s.time) < 0):
                order = np.argsort(s.time, kind="stable")
                s.time, s.value = s.time[order], s.value[order]


class LiveEstimator:
    """Frames in, drawbar rows out: the streaming twin of :func:`jaxcvt.pipeline.drawbar_from_log` (causal).

    ``feed(frames)`` returns the new 100 Hz rows (columns :data:`LIVE_COLUMNS`) that the batch
    completed; ``finish()`` returns the last ones and closes the decoder. ``settle_s``: seconds of
    log time after the first engine-speed sample over which sources and the pinion-speed mode
    are chosen (the offline run chooses them over the whole log).
    """

    def __init__(
        self,
        params: Params,
        table: InverseTable,
        consts: DrawbarConstants,
        *,
        dbc: Any = None,
        settle_s: float = DEFAULT_SETTLE_S,
        dtype: Any = None,
    ) -> None:
        if params.prep.v_grd_source == "gnss":
            raise ConfigError(
                f"{params.source}: prep.v_grd_source = 'gnss' needs a GNSS sidecar, which the live path does not "
                "read; choose 'gbsd' or 'vds' for live use"
            )
        if not (settle_s >= 0 and math.isfinite(settle_s)):
            raise ConfigError(f"settle time {settle_s} s must be a finite number >= 0")
        self.params = params
        self.table = table
        self.consts = consts
        self.dtype = dtype if dtype is not None else jnp.float32
        self.pipeline = Pipeline(params, table, consts, self.dtype)
        self.stream: PipelineStream | None = None  # once settled
        self.settle_s = float(settle_s)
        self.decoder = Decoder(dbc, params.can)
        self.fs = float(params.prep.fs)
        self.cp: CausalPreprocessor | None = None  # once settled
        self.window = SettlingWindow(params.can.engine_source, self.settle_s)
        self._engine_key: tuple[int, int] | None = None  # the engine-speed source, once settled
        self._t_settle = math.nan  # log time at which sources were chosen
        self._until = -math.inf  # newest finite engine-speed sample: rows are complete up to here
        self._k_pulled = -(2**62)  # grid index of the last pull
        self.rows = 0
        self.valid_rows = 0
        self.notes: list[str] = []
        self._noted: set[str] = set()
        self._finished = False

    # ------------------------------------------------------------------ public

    @property
    def settled(self) -> bool:
        return self.cp is not None

    @property
    def settle_time(self) -> float:
        """Log time at which sources were chosen (NaN before)."""
        return self._t_settle

    def warm_up(self, max_rows: int = MAX_BUCKET) -> None:
        """Compile the estimator for the padded batch sizes up to ``max_rows`` (before the bus opens)."""
        self.pipeline.warm_up(PREP_COLUMNS, max_rows)

    def feed(self, frames: FrameTable, *, pull: bool = True) -> pd.DataFrame:
        """Decode one batch (time order), preprocess and estimate; the rows it completed (:meth:`feed_columns`)."""
        return to_frame(self.feed_columns(frames, pull=pull), LIVE_COLUMNS)

    def pull(self) -> pd.DataFrame:
        """The rows completed by what has been fed so far (none before the settling window ends)."""
        return to_frame(self.pull_columns(), LIVE_COLUMNS)

    def finish(self) -> pd.DataFrame:
        """End of the stream: the last rows (:meth:`finish_columns`)."""
        return to_frame(self.finish_columns(), LIVE_COLUMNS)

    def feed_columns(self, frames: FrameTable, *, pull: bool = True) -> Columns:
        """Decode one batch (time order), preprocess and estimate; the rows it completed, as columns.

        ``pull=False`` only decodes and pushes (the rows come with a later :meth:`pull_columns`): the
        fixed cost of a pull is then shared by the batches in between; the rows are the same.
        """
        if len(frames) == 0:
            return empty_rows()
        new = self.decoder.feed(frames)
        if self.cp is None:
            self.window.add(new)
            t_end = float(np.nanmax(frames.timestamp)) if np.isfinite(frames.timestamp).any() else math.nan
            if not self._window_closes(t_end):
                return empty_rows()
            self._start()
        else:
            assert self.stream is not None
            self.stream.push(new)
            self._advance(new)
        return self._pull() if pull else empty_rows()

    def pull_columns(self) -> Columns:
        """The rows completed by what has been fed so far (none before the settling window ends)."""
        return self._pull() if self.cp is not None else empty_rows()

    def finish_columns(self) -> Columns:
        """End of the stream: choose sources now if not yet done, emit the last rows, close the decoder."""
        out = empty_rows()
        if self.cp is None and self.window.engine_key is not None:
            try:
                self._start()
                out = self._pull()
            except CanDecodeError as exc:
                self._note(str(exc))
        if not self._finished:
            self._finished = True
            self.decoder.finish()
        return out

    def report(self) -> dict[str, Any]:
        """JSON-ready counts: decoding, transport protocol, preprocessing, rows, notes."""
        d: dict[str, Any] = {
            "settled": self.settled,
            "settle_s": self.settle_s,
            "settle_time": self._t_settle,
            "rows": self.rows,
            "valid_rows": self.valid_rows,
            "decode": self.decoder.stats.to_dict(),
            "notes": list(self.notes),
        }
        if self.cp is not None:
            d["prep"] = self.cp.report.to_dict()
        return d

    # ------------------------------------------------------------------ steps

    def _note(self, text: str) -> None:
        if text not in self._noted:
            self._noted.add(text)
            self.notes.append(text)

    def _window_closes(self, t_end: float) -> bool:
        """Whether the settling window ends with this batch; without engine speed, keep the window small."""
        win = self.window
        if win.engine_key is None:
            if math.isfinite(t_end):
                win.compact(t_end, self.settle_s + self.params.prep.causal_lag + 1.0)
            seen = win.engine_sources_seen()
            if seen:
                self._note(
                    f"no engine speed (SPN {SPN_ENGINE_SPEED}) from source address {self.params.can.engine_source}; "
                    f"sources sending it: {seen}: set can.engine_source (waiting)"
                )
            return False
        return win.closes_at(t_end)

    def _start(self) -> None:
        """Choose sources and the pinion-speed mode as the offline run does, then replay the window."""
        window = self.window
        window.sort()
        choice = resolve_sources(window, self.params, None)
        sources = choice.sources
        cp = CausalPreprocessor(self.params, sources=sources, pin_mode=choice.pin_mode, gnss=False)
        choice.note(cp.report)
        for (spn, sa), s in window.series.items():
            cp.push(spn, sa, s.time, s.value)
        self.cp = cp
        self.stream = self.pipeline.stream(cp, padded=True)
        self._engine_key = sources["omega_ice"]
        eng = window.series.get(self._engine_key)
        self.window = SettlingWindow(self.params.can.engine_source, self.settle_s)
        if eng is not None:
            fin = np.isfinite(eng.value)
            if fin.any():
                self._until = float(eng.time[fin].max())
        self._t_settle = self._until
        for m in choice.missing:
            self._note(f"missing at start: {m}")
        for m in choice.derived:
            self._note(f"derived: {m}")

    def _advance(self, new: Decoded) -> None:
        """Pull up to the newest finite engine-speed sample (as the offline run's one pull does)."""
        got = new.get(self._engine_key) if self._engine_key is not None else None
        if got is not None:
            t, v = got
            fin = np.isfinite(v) & np.isfinite(t)
            if fin.any():
                self._until = max(self._until, float(t[fin].max()))

    def _pull(self) -> Columns:
        if self.stream is None or not math.isfinite(self._until):
            return empty_rows()
        # A pull that cannot reach a new grid time would emit nothing; skip it (its cost is fixed).
        # Pulling less often changes no row: each pull still sees every sample up to its time.
        k_until = math.floor(self._until * self.fs)
        if k_until <= self._k_pulled:
            return empty_rows()
        self._k_pulled = k_until
        out = self.stream.pull(self._until)
        n = n_rows(out)
        if n == 0:
            return empty_rows()
        self.rows += n
        self.valid_rows += int(np.count_nonzero(out["valid"]))
        return out

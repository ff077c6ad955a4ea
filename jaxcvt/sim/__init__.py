"""Synthetic missions and the J1939 log writer (ground truth for tests, the demo and the benchmarks).

Pipeline (docs/sim.md): :func:`make_mission` (seeded 100 Hz mission profile) ->
:func:`jaxcvt.sim.forward.forward` (kept in its module: the name is the module's)
(engine and transmission state through the direct solver, cut to the machine's limits) ->
:func:`wheel_forces` (WFT channels, Eq. 8) -> :func:`build_frames` / :func:`write_log` (J1939 traffic
in BLF, ASC, candump or MF4) and the truth Parquet; :func:`simulate` does all of it
(``jaxcvt simulate``).
"""

from jaxcvt.sim.forward import TRUTH_COLUMNS, TRUTH_UNITS, ForwardResult
from jaxcvt.sim.missions import MISSIONS, MODES, MissionProfile, make_mission
from jaxcvt.sim.run import SimulationOutput, simulate, write_truth, write_wft_csv
from jaxcvt.sim.writer import FORMATS, LOG_START, WFT_PGN, build_frames, wheel_forces, write_log

__all__ = [
    "FORMATS",
    "LOG_START",
    "MISSIONS",
    "MODES",
    "TRUTH_COLUMNS",
    "TRUTH_UNITS",
    "WFT_PGN",
    "ForwardResult",
    "MissionProfile",
    "SimulationOutput",
    "build_frames",
    "make_mission",
    "simulate",
    "wheel_forces",
    "write_log",
    "write_truth",
    "write_wft_csv",
]

"""What the simulator offers, by name: missions and log formats (standard library only).

``jaxcvt simulate --help`` builds its choices from here without loading numpy, JAX or python-can.
"""

from __future__ import annotations

__all__ = ["FORMATS", "MISSIONS"]

#: Mission names accepted by :func:`jaxcvt.sim.missions.make_mission` and ``jaxcvt simulate --mission``
#: (docs/sim.md, section Missions).
MISSIONS = ("RT1", "RT2", "RT3", "FD1", "FD2", "FD3", "FT1", "FT2", "idle", "headland", "day", "season")
#: Log formats of :func:`jaxcvt.sim.writer.write_log` and their file suffixes.
FORMATS = {"blf": ".blf", "asc": ".asc", "candump": ".log", "mf4": ".mf4"}

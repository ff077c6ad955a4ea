"""jaxcvt: drawbar force and fuel mapping of hydromechanical-CVT tractors from J1939 CAN logs.

The data flow one way: parameters -> efficiency maps and nets -> transmission solver ->
tables -> (CAN log -> frames -> J1939 -> signals -> 100 Hz filtered) -> estimate -> analysis.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("jaxcvt")
except PackageNotFoundError:  # running from a source tree without an install
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]

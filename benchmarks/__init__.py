"""jaxcvt's benchmark suite: ``python -m benchmarks SUITE --json``.

Each suite is a module ``benchmarks/<suite>.py`` with ``run(quick: bool) -> dict``
returning its figures; the runner adds the machine description and prints one JSON
object. Ratios are always measured in one run (shared, noisy machines).
"""

SUITES = (
    "nets",
    "tables",
    "readers",
    "can",
    "estimate",
    "fleet",
    "live",
    "report",
    "cli",
    "modes",
    "ingest",
    "calibrate",
    "accuracy",
)

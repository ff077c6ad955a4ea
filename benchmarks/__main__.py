"""Run one benchmark suite (or ``all``) and print one JSON object."""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time

from benchmarks import SUITES
from benchmarks._common import machine


def _run_suite(name: str, quick: bool) -> dict:
    module = importlib.import_module(f"benchmarks.{name}")
    t0 = time.perf_counter()
    figures = module.run(quick=quick)
    figures.setdefault("suite", name)
    figures["wall_s"] = round(time.perf_counter() - t0, 3)
    return figures


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
    parser.add_argument("suite", choices=[*SUITES, "all"], help="which suite to run")
    parser.add_argument("--json", action="store_true", help="print one JSON object (the default output)")
    parser.add_argument("--quick", action="store_true", help="smaller sizes, for a smoke test")
    args = parser.parse_args(argv)
    if args.suite == "all":
        out: dict = {"machine": machine(), "suites": {}}
        for name in SUITES:
            try:
                out["suites"][name] = _run_suite(name, args.quick)
            except ModuleNotFoundError as exc:
                if exc.name != f"benchmarks.{name}":
                    raise
                out["suites"][name] = {"status": "not built yet"}
    else:
        out = _run_suite(args.suite, args.quick)
        out["machine"] = machine()
    json.dump(out, sys.stdout, indent=None if args.json else 2, default=float)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

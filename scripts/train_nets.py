"""Reproduce the committed efficiency nets: build the maps, train the four nets, print Table A1.

    JAX_PLATFORMS=cpu .venv/bin/python scripts/train_nets.py [--params F] [--out DIR] [--work out]

The same as ``jaxcvt maps build --out out/maps.h5`` followed by
``jaxcvt nets train --maps out/maps.h5 --max-train 100000`` (the settings of the committed
nets: seed sizes 19/18/15/14, 1000 epochs, 100,000 training rows, init seed 0). About 25 minutes
on a busy 2-core machine, most of it the two U1 nets. Not part of any build or test.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from jaxcvt.cli import main as cli


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--params", type=Path, default=None, help="parameter file (default: tables/default.toml)")
    ap.add_argument("--out", type=Path, default=None, help="nets directory (default: jaxcvt/data/snn)")
    ap.add_argument("--work", type=Path, default=Path("out"), help="where the maps file is written")
    args = ap.parse_args(argv)
    maps = args.work / "maps.h5"
    build = ["maps", "build", "--out", str(maps)] + (["--params", str(args.params)] if args.params else [])
    rc = cli(build)
    if rc:
        return rc
    train = ["nets", "train", "--maps", str(maps), "--max-train", "100000"]
    train += ["--out", str(args.out)] if args.out else []
    return cli(train)


if __name__ == "__main__":
    sys.exit(main())

"""Batch drawbar mapping of a fleet of CAN logs: the same as ``jaxcvt map`` (docs/fleet.md).

    python scripts/map_drawbar.py LOGS... --out DIR [--params F] [--scheduler ADDRESS | --workers N]

Exit status: 0 every file ok, 3 some files truncated or failed (see DIR/manifest.csv), 2 fatal.
"""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    from jaxcvt.commands.map import add_map_arguments, handler
    from jaxcvt.errors import JaxcvtError

    parser = argparse.ArgumentParser(prog="map_drawbar", description=__doc__.split("\n\n")[0])
    add_map_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return handler(args)
    except JaxcvtError as exc:
        print(f"map_drawbar: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("map_drawbar: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

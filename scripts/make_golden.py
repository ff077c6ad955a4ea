"""Regenerate ``tables/golden.csv``: about 500 points of the default table, inputs and expected outputs.

    python scripts/make_golden.py [--table FILE] [--params tables/default.toml] [--out tables/golden.csv]

Without ``--table`` it builds the default table (float32) first. Regenerate whenever the nets or
the solver change on purpose; ``tests/test_tables_golden.py`` rebuilds the table and compares.

Sampling (fixed seed): per stage, points spread over the grid, a share of pressure-limited points,
points at both ends of the sweep (the shifts) and overrun points (T_ice < 0). Points at the
pinion's standstill (|omega_pin| < 1 rad/s, bit 32) and bit-256 points are left out: float32
resolves them only to ~1e-4 relative, so they would test rounding, not the model. Only converged
points are sampled: an unconverged point stops wherever the iteration cap leaves it, so its values
are not a solution to reproduce, and a float32 build solves those points again in float64
(docs/tables.md, 'How the grid is solved'), which moves them by design.
"""

from __future__ import annotations

import argparse
import csv
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from jaxcvt.config import load_params  # noqa: E402
from jaxcvt.tables.build import build_tables  # noqa: E402
from jaxcvt.tables.store import open_tables  # noqa: E402
from jaxcvt.transmission.flags import BACKWARDS, MODE_MISMATCH, PRESSURE  # noqa: E402

#: Output columns compared by the golden test (inputs first).
INPUTS = ("stage", "i_T", "i_omega", "i_lam", "T_ice", "omega_ice", "lam")
FLOATS = ("omega_pin", "T_pin", "omega_u1", "omega_u2", "T_u1", "T_u2", "p", "eta_vol_u1", "eta_mec_u1",
          "eta_vol_u2", "eta_mec_u2", "eta_total", "T_ice_effective")  # fmt: skip
EXACT = ("converged", "limits")


def sample_points(path: Path, n_total: int, seed: int) -> list[dict[str, object]]:
    rng = np.random.default_rng(seed)
    rows: list[dict[str, object]] = []
    with open_tables(path) as t:
        K = t.n_stages
        per = n_total // K
        for k in range(1, K + 1):
            g = t.stage(k)
            f = {name: g[name][...] for name in (*FLOATS, *EXACT)}
            ok = ((f["limits"] & (BACKWARDS | MODE_MISMATCH)) == 0) & (np.abs(f["omega_pin"]) >= 1.0) & f["converged"]
            T = t.T_ice[:, None, None]
            lam_idx = np.arange(t.lam.size)[None, None, :]
            sa = t.stage_attrs(k)
            ends = {int(np.argmin(np.abs(t.lam - sa["lam_start"]))), int(np.argmin(np.abs(t.lam - sa["lam_end"])))}
            pools = [
                (ok & ((f["limits"] & PRESSURE) != 0), per // 5),
                (ok & np.isin(lam_idx, list(ends)), per // 5),
                (ok & (T < 0), per // 5),
            ]
            chosen: set[tuple[int, int, int]] = set()
            for mask, n in pools:
                cells = np.argwhere(mask)
                if len(cells) == 0:
                    continue
                for c in cells[rng.choice(len(cells), min(n, len(cells)), replace=False)]:
                    chosen.add((int(c[0]), int(c[1]), int(c[2])))
            # the rest spread over the whole grid, until the stage has its share
            cells = np.argwhere(ok)
            while len(chosen) < per and len(chosen) < len(cells):
                c = cells[rng.integers(len(cells))]
                chosen.add((int(c[0]), int(c[1]), int(c[2])))
            for iT, iW, iL in sorted(chosen):
                row: dict[str, object] = {
                    "stage": k, "i_T": iT, "i_omega": iW, "i_lam": iL,
                    "T_ice": repr(float(t.T_ice[iT])), "omega_ice": repr(float(t.omega_ice[iW])),
                    "lam": repr(float(t.lam[iL])),
                }  # fmt: skip
                for name in FLOATS:
                    row[name] = repr(float(f[name][iT, iW, iL]))
                row["converged"] = int(bool(f["converged"][iT, iW, iL]))
                row["limits"] = int(f["limits"][iT, iW, iL])
                rows.append(row)
        header = {
            "params_sha256": str(t.attrs["params_sha256"]),
            "dtype": str(t.attrs["dtype"]),
            "jaxcvt_version": str(t.attrs["jaxcvt_version"]),
            "created_utc": str(t.attrs["created_utc"]),
        }
    rows.insert(0, header)  # type: ignore[arg-type]
    return rows


def write_golden(rows: list[dict[str, object]], out: Path) -> None:
    header, points = rows[0], rows[1:]
    tmp = out.with_name(out.name + ".tmp")
    with open(tmp, "w", newline="") as fh:
        fh.write("# jaxcvt golden points of the default table; regenerate with scripts/make_golden.py\n")
        for key, value in header.items():
            fh.write(f"# {key} = {value}\n")
        w = csv.DictWriter(fh, fieldnames=[*INPUTS, *FLOATS, *EXACT])
        w.writeheader()
        w.writerows(points)
    tmp.replace(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--table", type=Path, default=None, help="existing default table (else it is built)")
    ap.add_argument("--params", type=Path, default=ROOT / "tables" / "default.toml")
    ap.add_argument("--out", type=Path, default=ROOT / "tables" / "golden.csv")
    ap.add_argument("--n", type=int, default=500, help="about this many points")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    params = load_params(args.params)
    with tempfile.TemporaryDirectory() as d:
        table = args.table
        if table is None:
            table = Path(d) / "default.h5"
            build_tables(params, table)
        with open_tables(table, params):  # the table must match the parameters and nets in use
            pass
        rows = sample_points(table, args.n, args.seed)
    write_golden(rows, args.out)
    print(f"wrote {args.out}: {len(rows) - 1} points")
    return 0


if __name__ == "__main__":
    sys.exit(main())

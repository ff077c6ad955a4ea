"""The HDF5 table file: schema, atomic writer and the provenance-checking reader.

``docs/tables.md`` is the format contract; this module implements it. Layout::

    /                 attrs: format="jaxcvt-tables", format_version=1, jaxcvt_version, params_toml,
                             params_sha256, dtype, toll, max_iter, lossless, created_utc, n_stages, ...
    /axes/T_ice       (nT,)  N m
    /axes/omega_ice   (nW,)  rad/s
    /axes/lam         (nL,)  -     ascending, (i - n)/n
    /stageK/<field>   (nT, nW, nL) for every field of STAGE_FIELDS; attrs member, tau, k, lam_start,
                                   lam_end, sweep, index
    /inverse/omega_pin (nP,) rad/s uniform from 0
    /inverse/<field>  (nT, nW, nP) for every field of INVERSE_FIELDS
    /params           attrs: SI model constants (p_max, omega_u1_max, ...)

Files are written to a temporary name in the target folder and renamed when complete, so a
reader never sees half a table. Reading never executes anything from the file.
"""

from __future__ import annotations

import functools
import hashlib
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, Literal, NamedTuple

import h5py
import numpy as np

from jaxcvt import __version__
from jaxcvt.errors import TableError
from jaxcvt.hydro.netfile import nets_digest

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "INVERSE_FIELDS",
    "ROOT_ATTRS",
    "SOLVER_SOURCES",
    "STAGE_ATTRS",
    "STAGE_FIELDS",
    "FieldSpec",
    "TableWriter",
    "Tables",
    "expected_digest",
    "open_tables",
    "solver_code",
]

FORMAT = "jaxcvt-tables"
FORMAT_VERSION = 1

Kind = Literal["float", "int32", "bool", "uint8"]


class FieldSpec(NamedTuple):
    """One dataset: unit string (SI), stored kind, one-line description."""

    units: str
    kind: Kind
    description: str


#: Per-stage datasets, exactly the solver's PointState fields, in its order.
STAGE_FIELDS: dict[str, FieldSpec] = {
    "omega_pin": FieldSpec("rad/s", "float", "pinion (transmission output) shaft speed"),
    "T_pin": FieldSpec("N m", "float", "pinion shaft torque delivered to the driveline"),
    "omega_u1": FieldSpec("rad/s", "float", "speed of hydrostatic unit U1 (variable displacement)"),
    "omega_u2": FieldSpec("rad/s", "float", "speed of hydrostatic unit U2 (fixed displacement)"),
    "T_u1": FieldSpec("N m", "float", "shaft torque of U1"),
    "T_u2": FieldSpec("N m", "float", "shaft torque of U2"),
    "p": FieldSpec("Pa", "float", "HST pressure difference (A.8), signed"),
    "eta_vol_u1": FieldSpec("-", "float", "volumetric efficiency of U1 (net, A.12)"),
    "eta_mec_u1": FieldSpec("-", "float", "hydromechanical efficiency of U1 (net, A.12)"),
    "eta_vol_u2": FieldSpec("-", "float", "volumetric efficiency of U2 (net, A.12)"),
    "eta_mec_u2": FieldSpec("-", "float", "hydromechanical efficiency of U2 (net, A.12)"),
    "eta_total": FieldSpec("-", "float", "transmission efficiency: pinion power over engine power"),
    "T_ice_effective": FieldSpec(
        "N m", "float", "engine torque the transmission accepts (below T_ice where a limit acted)"
    ),
    "iterations": FieldSpec("-", "int32", "iterations of the convergence loop"),
    "converged": FieldSpec("-", "bool", "stopping rule met within the iteration cap"),
    "limits": FieldSpec(
        "-",
        "int32",
        "flag bits: 1 U1 speed, 2 U2 speed, 4 pressure, 8 wheel torque, 16 net input clamped, "
        "32 pinion backwards, 128 not converged, 256 power directions contradict the loss-free modes",
    ),
}

#: Inverse (estimation) table datasets on (T_ice, omega_ice, omega_pin).
INVERSE_FIELDS: dict[str, FieldSpec] = {
    "T_pin": FieldSpec("N m", "float", "pinion torque at this pinion speed (NaN where unreachable)"),
    "lam": FieldSpec("-", "float", "swash position that gives this pinion speed (NaN where unreachable)"),
    "stage": FieldSpec("-", "uint8", "stage number 1..K that reaches this pinion speed; 0 where unreachable"),
    "eta_total": FieldSpec("-", "float", "transmission efficiency (NaN where unreachable)"),
    "p": FieldSpec("Pa", "float", "HST pressure difference (NaN where unreachable)"),
    "converged": FieldSpec("-", "bool", "both bracketing forward points converged (false where unreachable)"),
    "limits": FieldSpec(
        "-", "int32", "OR of the bracketing points' flag bits, plus 64 where a second stage reaches the same speed"
    ),
}

#: Root attributes every table has.
ROOT_ATTRS = (
    "format",
    "format_version",
    "jaxcvt_version",
    "params_toml",
    "params_sha256",
    "dtype",
    "toll",
    "max_iter",
    "lossless",
    "created_utc",
    "n_stages",
)
#: Attributes of every /stageK group.
STAGE_ATTRS = ("member", "tau", "k", "lam_start", "lam_end", "sweep", "index")
_AXES_UNITS = {"T_ice": "N m", "omega_ice": "rad/s", "lam": "-"}


def _np_dtype(kind: Kind, float_dtype: np.dtype) -> np.dtype:
    return {"float": float_dtype, "int32": np.dtype(np.int32), "bool": np.dtype(np.bool_), "uint8": np.dtype(np.uint8)}[
        kind
    ]


def _attr(value: Any) -> Any:
    """HDF5-storable attribute value (str stays str, Python scalars stay scalars)."""
    if isinstance(value, bool | np.bool_):
        return np.bool_(value)
    return value


class TableWriter:
    """Write one table file atomically: datasets are created up front and filled block by block.

    Use as a context manager; :meth:`commit` renames the finished temporary file onto ``path``.
    Leaving the block without committing (an error, Ctrl-C) removes the temporary file.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        T_ice: np.ndarray,
        omega_ice: np.ndarray,
        lam: np.ndarray,
        float_dtype: np.dtype | type,
        root_attrs: Mapping[str, Any],
        params_attrs: Mapping[str, Any],
        stage_attrs: Sequence[Mapping[str, Any]],
        compression: str | None = "gzip",
        compression_opts: int | None = 1,
    ) -> None:
        self.path = Path(path)
        self.float_dtype = np.dtype(float_dtype)
        self.shape = (T_ice.size, omega_ice.size, lam.size)
        self.n_stages = len(stage_attrs)
        self._comp: dict[str, Any] = {}
        if compression:
            self._comp = {"compression": compression, "shuffle": True}
            if compression == "gzip":
                self._comp["compression_opts"] = compression_opts
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise TableError(f"{self.path}: cannot create the output folder: {exc}") from None
        self.tmp = self.path.with_name(f".{self.path.name}.tmp-{os.getpid()}")
        try:
            self.h5 = h5py.File(self.tmp, "w")
        except OSError as exc:
            raise TableError(f"{self.path}: cannot write the table file: {exc}") from None
        h5 = self.h5
        for key, value in root_attrs.items():
            h5.attrs[key] = _attr(value)
        h5.attrs["n_stages"] = np.int32(self.n_stages)
        axes = h5.create_group("axes")
        for name, values in (("T_ice", T_ice), ("omega_ice", omega_ice), ("lam", lam)):
            # axes are float64 in every table: exact uniform steps for the lookups
            ds = axes.create_dataset(name, data=np.asarray(values, dtype=np.float64))
            ds.attrs["units"] = _AXES_UNITS[name]
        axes["lam"].attrs["description"] = "swash position (i - n)/n, ascending; a stage's sweep is its attribute"
        axes["T_ice"].attrs["description"] = "engine torque (below zero: overrun)"
        axes["omega_ice"].attrs["description"] = "engine speed"
        grp = h5.create_group("params")
        for key, value in params_attrs.items():
            grp.attrs[key] = _attr(value)
        _nT, nW, nL = self.shape
        for k, attrs in enumerate(stage_attrs, start=1):
            g = h5.create_group(f"stage{k}")
            for key, value in attrs.items():
                g.attrs[key] = _attr(value)
            for name, spec in STAGE_FIELDS.items():
                ds = g.create_dataset(
                    name,
                    shape=self.shape,
                    dtype=_np_dtype(spec.kind, self.float_dtype),
                    chunks=(1, nW, nL),
                    **self._comp,
                )
                ds.attrs["units"] = spec.units
                ds.attrs["description"] = spec.description
        self._committed = False

    def write_stage_block(self, stage: int, t0: int, fields: Mapping[str, np.ndarray]) -> None:
        """Store rows ``t0..t0+n`` of stage number ``stage`` (1-based); ``fields`` shaped (n, nW, nL)."""
        g = self.h5[f"stage{stage}"]
        for name, spec in STAGE_FIELDS.items():
            block = np.asarray(fields[name], dtype=_np_dtype(spec.kind, self.float_dtype))
            g[name][t0 : t0 + block.shape[0]] = block

    def read_stage_block(self, stage: int, t0: int, t1: int, names: tuple[str, ...]) -> dict[str, np.ndarray]:
        """Read back rows ``t0..t1`` of some fields of a stage already written (for the inverse pass)."""
        g = self.h5[f"stage{stage}"]
        return {name: g[name][t0:t1] for name in names}

    def create_inverse(self, omega_pin: np.ndarray, attrs: Mapping[str, Any]) -> None:
        """Create ``/inverse`` with its pinion-speed axis."""
        g = self.h5.create_group("inverse")
        for key, value in attrs.items():
            g.attrs[key] = _attr(value)
        ax = g.create_dataset("omega_pin", data=np.asarray(omega_pin, dtype=np.float64))
        ax.attrs["units"] = "rad/s"
        ax.attrs["description"] = "uniform pinion-speed axis from 0"
        nT, nW, _ = self.shape
        shape = (nT, nW, omega_pin.size)
        for name, spec in INVERSE_FIELDS.items():
            ds = g.create_dataset(
                name,
                shape=shape,
                dtype=_np_dtype(spec.kind, self.float_dtype),
                chunks=(1, nW, omega_pin.size),
                **self._comp,
            )
            ds.attrs["units"] = spec.units
            ds.attrs["description"] = spec.description

    def write_inverse_block(self, t0: int, fields: Mapping[str, np.ndarray]) -> None:
        g = self.h5["inverse"]
        for name, spec in INVERSE_FIELDS.items():
            block = np.asarray(fields[name], dtype=_np_dtype(spec.kind, self.float_dtype))
            g[name][t0 : t0 + block.shape[0]] = block

    def set_attrs(self, attrs: Mapping[str, Any], group: str = "/") -> None:
        for key, value in attrs.items():
            self.h5[group].attrs[key] = _attr(value)

    def commit(self) -> Path:
        """Close the temporary file and rename it onto the target path."""
        self.h5.close()
        os.replace(self.tmp, self.path)
        self._committed = True
        return self.path

    def abort(self) -> None:
        try:
            self.h5.close()
        finally:
            self.tmp.unlink(missing_ok=True)

    def __enter__(self) -> TableWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if not self._committed:
            self.abort()


# --------------------------------------------------------------------------- reading

#: The sources whose code decides a table's content (the solver, the grid, the engine, the build, the
#: inverse, the file layout, the nets' evaluation), relative to the package. ``solver_code`` hashes them.
SOLVER_SOURCES = (
    "transmission/model.py",
    "transmission/layout.py",
    "transmission/flags.py",
    "transmission/stopping.py",
    "transmission/summary.py",
    "tables/engine.py",
    "tables/build.py",
    "tables/inverse.py",
    "tables/grid.py",
    "tables/store.py",
    "tables/dtypes.py",
    "hydro/snn.py",
)


@functools.cache
def solver_code() -> str:
    """The solver's code identity: ``<jaxcvt version>+<SHA-256 of SOLVER_SOURCES, first 16 hex digits>``.

    Stored as the root attribute ``solver_code`` of every table; a table whose code identity differs
    from the running jaxcvt's is refused by :func:`open_tables` with parameters (and rebuilt by the
    table cache), so a changed solver never meets a table an older one wrote.
    """
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for rel in SOLVER_SOURCES:
        h.update(rel.encode() + b"\0" + (root / rel).read_bytes() + b"\0")
    return f"{__version__}+{h.hexdigest()[:16]}"


def expected_digest(params: Any, nets_dir: str | Path | None = None, *, lossless: bool = False) -> str:
    """The ``params_sha256`` a table built from ``params`` and the nets in ``nets_dir`` carries.

    A loss-free table does not depend on the nets: it hashes the parameters with ``b"lossless"``.
    """
    if lossless:
        return params.tables_digest(b"lossless")
    return params.tables_digest(nets_digest(nets_dir))


class Tables:
    """A table file opened read-only; validated against the schema on open.

    Datasets are read lazily through h5py (``tables.stage(1)["T_pin"][...]``); use
    :meth:`read_inverse` to load the estimation table into memory.
    """

    def __init__(self, path: Path, h5: h5py.File) -> None:
        self.path = path
        self.h5 = h5
        self.attrs: dict[str, Any] = {k: _plain(v) for k, v in h5.attrs.items()}
        self.params: dict[str, Any] = {k: _plain(v) for k, v in h5["params"].attrs.items()}
        self.n_stages = int(self.attrs["n_stages"])
        self.T_ice = np.asarray(h5["axes/T_ice"][...], dtype=np.float64)
        self.omega_ice = np.asarray(h5["axes/omega_ice"][...], dtype=np.float64)
        self.lam = np.asarray(h5["axes/lam"][...], dtype=np.float64)

    @property
    def shape(self) -> tuple[int, int, int]:
        return (self.T_ice.size, self.omega_ice.size, self.lam.size)

    @property
    def dtype(self) -> np.dtype:
        return np.dtype(str(self.attrs["dtype"]))

    def stage(self, k: int) -> h5py.Group:
        """Group ``/stageK`` (k is 1-based)."""
        if not 1 <= k <= self.n_stages:
            raise TableError(f"{self.path}: no stage {k}; the table has stages 1..{self.n_stages}")
        return self.h5[f"stage{k}"]

    def stage_attrs(self, k: int) -> dict[str, Any]:
        return {key: _plain(v) for key, v in self.stage(k).attrs.items()}

    @property
    def omega_pin_axis(self) -> np.ndarray:
        return np.asarray(self.h5["inverse/omega_pin"][...], dtype=np.float64)

    def read_inverse(self) -> dict[str, np.ndarray]:
        """The inverse table in memory: ``omega_pin`` axis plus every INVERSE_FIELDS array (nT, nW, nP)."""
        g = self.h5["inverse"]
        out = {name: g[name][...] for name in INVERSE_FIELDS}
        out["omega_pin"] = g["omega_pin"][...]
        return out

    def close(self) -> None:
        self.h5.close()

    def __enter__(self) -> Tables:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _plain(v: Any) -> Any:
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.generic):
        return v.item()
    return v


def _validate(path: Path, h5: h5py.File) -> None:
    fmt = _plain(h5.attrs.get("format", ""))
    if fmt != FORMAT:
        raise TableError(f"{path}: not a jaxcvt table (root attribute format = {fmt!r}, expected {FORMAT!r})")
    version = _plain(h5.attrs.get("format_version", -1))
    if version != FORMAT_VERSION:
        raise TableError(
            f"{path}: table format_version {version}, this jaxcvt reads {FORMAT_VERSION}; rebuild it with "
            "'jaxcvt tables build'"
        )
    missing = [a for a in ROOT_ATTRS if a not in h5.attrs]
    if missing:
        raise TableError(f"{path}: root attribute(s) {missing} missing; the file is damaged, rebuild it")
    for name in ("axes/T_ice", "axes/omega_ice", "axes/lam", "inverse/omega_pin"):
        if name not in h5:
            raise TableError(f"{path}: dataset /{name} missing; the file is damaged, rebuild it")
    if "params" not in h5:
        raise TableError(f"{path}: group /params missing; the file is damaged, rebuild it")
    shape = (h5["axes/T_ice"].shape[0], h5["axes/omega_ice"].shape[0], h5["axes/lam"].shape[0])
    n_stages = int(_plain(h5.attrs["n_stages"]))
    for k in range(1, n_stages + 1):
        g = h5.get(f"stage{k}")
        if g is None:
            raise TableError(f"{path}: group /stage{k} missing (n_stages = {n_stages}); rebuild the table")
        for field in STAGE_FIELDS:
            if field not in g or g[field].shape != shape:
                raise TableError(f"{path}: /stage{k}/{field} missing or not shaped {shape}; rebuild the table")
    inv_shape = (*shape[:2], h5["inverse/omega_pin"].shape[0])
    for field in INVERSE_FIELDS:
        if field not in h5["inverse"] or h5["inverse"][field].shape != inv_shape:
            raise TableError(f"{path}: /inverse/{field} missing or not shaped {inv_shape}; rebuild the table")


def open_tables(
    path: str | Path,
    params: Any = None,
    *,
    allow_mismatch: bool = False,
    nets_dir: str | Path | None = None,
    digest: str | None = None,
) -> Tables:
    """Open and validate a table file.

    With ``params`` (a :class:`jaxcvt.config.Params`), the file's ``params_sha256`` must equal
    ``params.tables_digest(nets_digest(nets_dir))`` (or ``digest`` when given): a table built for
    other parameters or other nets raises :class:`TableError` unless ``allow_mismatch``.
    """
    p = Path(path)
    if not p.is_file():
        raise TableError(f"{p}: table file not found; build it with 'jaxcvt tables build --out {p}'")
    try:
        h5 = h5py.File(p, "r")
    except OSError as exc:
        raise TableError(f"{p}: not a readable HDF5 table: {exc}") from None
    try:
        _validate(p, h5)
        tables = Tables(p, h5)
        if params is not None and not allow_mismatch:
            lossless = bool(tables.attrs["lossless"])
            want = digest if digest is not None else expected_digest(params, nets_dir, lossless=lossless)
            have = str(tables.attrs["params_sha256"])
            rebuild = f"rebuild with 'jaxcvt tables build --params {getattr(params, 'source', 'FILE')} --out {p}'"
            if want != have:
                raise TableError(
                    f"{p}: built for other parameters or nets (params_sha256 {have[:12]}..., the parameters in use"
                    f" from {getattr(params, 'source', '?')} give {want[:12]}...); {rebuild} or pass --allow-mismatch"
                )
            code = str(tables.attrs.get("solver_code", "none (written before jaxcvt recorded it)"))
            if code != solver_code():
                raise TableError(
                    f"{p}: built by other solver code (solver_code {code}, this jaxcvt is {solver_code()});"
                    f" {rebuild} or pass --allow-mismatch"
                )
    except BaseException:
        h5.close()
        raise
    return tables

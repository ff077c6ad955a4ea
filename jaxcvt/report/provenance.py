"""What a report was made from: version, parameters, table, input files, command line, warnings.

Every report carries one :class:`Provenance`, in its JSON (``provenance``) and at the end of
its page. Input files are listed with their size and SHA-256 (a fleet's from its manifest,
which hashed them already); the table by its file name, size and ``params_sha256`` (the hash of
everything that shaped it: the table-shaping parameter sections and the nets' weights, which
the table file records and :func:`jaxcvt.tables.store.open_tables` checks), not by hashing a
file of several hundred MB on every report. The warnings list every caveat a reader must know:
a failed physical check of the table, samples masked and why, files skipped or truncated.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import shlex
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from jaxcvt import __version__
from jaxcvt.report.page import esc

__all__ = ["InputFile", "Provenance", "command_line", "file_info", "table_info"]


@dataclass(frozen=True)
class InputFile:
    """One input file: its role (``log``, ``measured``, ...), path, size in bytes and SHA-256."""

    role: str
    path: str
    size: int
    sha256: str


def file_info(path: str | Path, role: str, sha256: str | None = None) -> InputFile:
    """Size and SHA-256 of ``path`` (``sha256`` when the caller hashed it already); a missing file says so."""
    p = Path(path)
    try:
        size = p.stat().st_size
    except OSError:
        return InputFile(role, str(p), -1, "file not found when the report was written")
    if sha256 is None:
        h = hashlib.sha256()
        with open(p, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
        sha256 = h.hexdigest()
    return InputFile(role, str(p), size, sha256)


def table_info(path: str | Path | None) -> dict[str, Any]:
    """Name, size and the recorded ``params_sha256`` / format of a table file (``{}`` without one)."""
    if path is None:
        return {}
    import h5py

    p = Path(path)
    info: dict[str, Any] = {"path": str(p)}
    try:
        info["size"] = p.stat().st_size
        with h5py.File(p, "r") as h5:
            for key in ("params_sha256", "format", "format_version", "jaxcvt_version", "dtype"):
                if key in h5.attrs:
                    v = h5.attrs[key]
                    info[key] = v.decode() if isinstance(v, bytes) else v.item() if hasattr(v, "item") else v
    except OSError as exc:
        info["error"] = f"cannot read the table file: {exc}"
    return info


def command_line(argv: Sequence[str] | None = None) -> str:
    """The command as typed (``sys.argv``), shell-quoted; ``jaxcvt`` for the console script."""
    args = list(sys.argv if argv is None else argv)
    if args and Path(args[0]).name in ("jaxcvt", "__main__.py", "cli.py"):
        args[0] = "jaxcvt"
    return " ".join(shlex.quote(a) for a in args)


@dataclass
class Provenance:
    """The provenance block of one report (see the module docstring)."""

    kind: str
    command: str = field(default_factory=command_line)
    params_file: str = ""
    params_sha256: str = ""
    table: dict[str, Any] = field(default_factory=dict)
    inputs: list[InputFile] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    jaxcvt_version: str = __version__
    created_utc: str = field(default_factory=lambda: _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"))

    @classmethod
    def from_params(cls, kind: str, params: Any, *, command: str | None = None, **kw: Any) -> Provenance:
        """From a :class:`jaxcvt.config.Params` (its ``source`` file name and ``text_sha256``)."""
        return cls(
            kind,
            command=command if command is not None else command_line(),
            params_file=str(getattr(params, "source", "")),
            params_sha256=str(getattr(params, "text_sha256", "")),
            **kw,
        )

    def add_input(self, path: str | Path, role: str, sha256: str | None = None) -> None:
        self.inputs.append(file_info(path, role, sha256))

    def warn(self, text: str) -> None:
        if text not in self.warnings:
            self.warnings.append(text)

    def warn_estimate(self, samples: int, valid: int, mask_rows: list[dict[str, Any]], prep: Any) -> None:
        """The warnings every report of an estimate carries: the share of masked samples with the most
        frequent reason (``mask_rows`` from ``report.sections.mask_reason_rows``) and each missing signal."""
        if samples and valid < samples:
            masked = [r for r in mask_rows if r["masks"]]
            most = f"; most often: {masked[0]['reason']} ({masked[0]['samples']:,})" if masked else ""
            share = 100 * (samples - valid) / samples
            self.warn(f"{samples - valid:,} of {samples:,} samples ({share:.1f} %) masked by the estimator{most}")
        for m in prep.get("missing", []) if isinstance(prep, dict) else []:
            self.warn(f"missing signal: {m}")

    def as_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["inputs"] = [asdict(i) for i in self.inputs]
        return d

    def html(self) -> str:
        """The provenance block of the page: warnings first, then where everything came from."""
        warn = (
            '<ul class="warnings">' + "".join(f"<li>{esc(w)}</li>" for w in self.warnings) + "</ul>"
            if self.warnings
            else "<p>none</p>"
        )
        t = self.table
        table = (
            f'<span class="path">{esc(Path(str(t.get("path", ""))).name)}</span>, '
            f"{esc(_size(t.get('size', -1)))}, params_sha256 "
            f'<span class="hash" data-prov="table_params_sha256">{esc(t.get("params_sha256", "?"))}</span>'
            if t
            else "none"
        )
        inputs = "".join(
            f'<tr><td>{esc(i.role)}</td><td class="path">{esc(i.path)}</td><td class="num">{esc(_size(i.size))}</td>'
            f'<td class="hash">{esc(i.sha256)}</td></tr>'
            for i in self.inputs
        )
        return (
            '<h2>Provenance</h2><h3>Warnings</h3><div class="warnings-block" data-prov="warnings">'
            f'{warn}</div><dl class="prov">'
            f'<dt>jaxcvt</dt><dd data-prov="jaxcvt_version">{esc(self.jaxcvt_version)}</dd>'
            f'<dt>command</dt><dd><code data-prov="command">{esc(self.command)}</code></dd>'
            f'<dt>parameters</dt><dd><span class="path">{esc(self.params_file or "none")}</span>, sha256 '
            f'<span class="hash" data-prov="params_sha256">{esc(self.params_sha256 or "-")}</span></dd>'
            f"<dt>table</dt><dd>{table}</dd>"
            f"<dt>written</dt><dd>{esc(self.created_utc)}</dd></dl>"
            "<h3>Input files</h3>"
            '<div class="scroll"><table data-prov="inputs"><thead><tr><th>role</th><th>file</th>'
            '<th class="num">size</th><th>sha256</th></tr></thead>'
            f"<tbody>{inputs}</tbody></table></div>"
        )


def _size(n: Any) -> str:
    try:
        b = int(n)
    except (TypeError, ValueError):
        return "?"
    if b < 0:
        return "missing"
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if b >= scale:
            return f"{b / scale:.1f} {unit}"
    return f"{b} B"

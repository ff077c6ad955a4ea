"""Shared fixtures: paths to the shipped parameter files and the real CAN logs."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
#: Real public CAN logs (read-only, never copied into the project).
CAN_DATA = ROOT.parent / "shared" / "data" / "can"
DEFAULT_TOML = ROOT / "tables" / "default.toml"


@pytest.fixture(scope="session")
def can_data() -> Path:
    if not CAN_DATA.is_dir():
        raise FileNotFoundError(f"{CAN_DATA}: the shared real CAN logs are required by the tests")
    return CAN_DATA


@pytest.fixture(scope="session")
def default_toml() -> Path:
    return DEFAULT_TOML


# float64 must work next to float32 (engineering standard): the test session enables x64 once,
# before any array exists, and every array API takes its dtype explicitly.
import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

"""Shared fixtures: the CLI binary the Python results are compared with."""

import os
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def coopsim_bin():
    path = pathlib.Path(os.environ.get("COOPSIM_BIN", ROOT / "target" / "debug" / "coopsim"))
    if not path.is_absolute():
        path = ROOT / path
    if not path.exists():
        pytest.skip(f"the coopsim CLI is not built at {path} (cargo build -p coopsim, or set COOPSIM_BIN)")
    return str(path)

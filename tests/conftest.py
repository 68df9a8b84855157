"""Shared fixtures: the real data beside the project (../shared/data or $VISIBILITY_DATA).

Outside CI a missing data folder skips the tests that need it, with the reason; in CI (CI=true) it fails them.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def data_dir() -> Path:
    return Path(os.environ.get("VISIBILITY_DATA", ROOT.parent / "shared" / "data"))


def _require(path: Path) -> Path:
    if not path.exists():
        msg = f"real data not found at {path} (set VISIBILITY_DATA or place ../shared/data beside the project)"
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail(msg)
        pytest.skip(msg)
    return path


@pytest.fixture(scope="session")
def data():
    """The real data folder (with ``calib/`` and ``meshes/``)."""
    return _require(data_dir())


@pytest.fixture(scope="session")
def calib_dir(data):
    return _require(data / "calib")


@pytest.fixture(scope="session")
def mesh_dir(data):
    return _require(data / "meshes")

"""The version is written once: in the package, read by the distribution's metadata and by
the NMEA 2000 product information (126996)."""

from __future__ import annotations

import importlib.metadata
import tomllib
from pathlib import Path

import gyroservice
from gyroservice.output.n2k_management import ProductInfo

PYPROJECT = Path(__file__).resolve().parent.parent / "pyproject.toml"


def test_version_written_once():
    assert importlib.metadata.version("gyroservice") == gyroservice.__version__
    assert ProductInfo().software_version == f"gyroservice {gyroservice.__version__}"
    if PYPROJECT.exists():  # a checkout (the wheel job runs the tests without it)
        project = tomllib.loads(PYPROJECT.read_text())["project"]
        assert "version" not in project and "version" in project["dynamic"]

"""Files shipped inside the package (``gyroservice/data/``), found with importlib.resources.

The built-in sensor profiles (``data/sensors/*.toml``), the default CAN IMU DBC
(``data/can-imu.dbc``) and the paper's tables (``data/paper2023_*.csv``) are package
data: they are in the wheel and in an editable install alike. In the checkout,
``config/sensors`` and ``config/can-imu.dbc`` are symlinks to them (one copy of each file).
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path


def data_path(*parts: str) -> Path:
    """Filesystem path of ``gyroservice/data/<parts...>`` (it need not exist).

    The package is installed as plain files (a wheel unpacked into site-packages, or an
    editable checkout), so the resource is a real path; a zipped install is refused."""
    res = files("gyroservice").joinpath("data", *parts)
    if not isinstance(res, Path):
        raise RuntimeError(
            f"gyroservice is installed in a form without plain files ({type(res).__name__}): "
            "install it from a wheel or source, not as a zip"
        )
    return res

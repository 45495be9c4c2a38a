"""Golden replays: the NMEA 2000 bytes of two fixed replays, compared byte for byte.

Each case simulates a raw capture with a fixed seed (``gyroservice simulate``), replays it
through the daemon pipeline data-clocked (``gyroservice replay --out``) and compares the
candump with the file stored in ``tests/golden/``. A refactor that changes what goes on the
bus, by one bit or one frame, fails here. When a change to the output is intended, regenerate
the file with ``GYROSERVICE_REGOLDEN=1 pytest tests/test_golden_replay.py`` and say in the
commit which frames changed and why.
"""

from __future__ import annotations

import difflib
import gzip
import os
import subprocess
import sys
from pathlib import Path

import pytest

GOLDEN_DIR = Path(__file__).parent / "golden"

CASES = {
    # A moored ship (swaying base), `auto`, navigation on: 127250/127251/127257, the
    # heartbeat and the proprietary status frame, 240 s of a FOG100 at 100 Hz.
    "quay-nav-fog100": {
        "simulate": [
            "--sensor",
            "fog100",
            "--format",
            "fog100",
            "--duration",
            "240",
            "--heading",
            "33",
            "--roll",
            "1",
            "--pitch",
            "-2",
            "--lat",
            "45",
            "--lon",
            "7",
            "--height",
            "100",
            "--seed",
            "7",
            "--motion",
            "quay",
            "--motion-seed",
            "3",
        ],
        "config": """
[site]
latitude_deg = 45.0
longitude_deg = 7.0
height_m = 100.0

[input]
driver = "fog100"
transport = "file"
url = "raw.bin"
rate_hz = 100.0
sensor = "fog100"

[alignment]
method = "auto"
duration_s = 60.0

[navigation]
enabled = true

[output.nmea2000]
enabled = true
interface = "virtual"
channel = "golden"
source_address = 128
""",
    },
    # A still base, `differential`, navigation off: a KVH 1750 at 1 kHz for 150 s.
    "still-differential-kvh1750": {
        "simulate": [
            "--sensor",
            "kvh1750",
            "--format",
            "kvh1750",
            "--duration",
            "150",
            "--heading",
            "200",
            "--roll",
            "-1",
            "--pitch",
            "0.5",
            "--lat",
            "52",
            "--lon",
            "4",
            "--height",
            "10",
            "--seed",
            "11",
        ],
        "config": """
[site]
latitude_deg = 52.0
longitude_deg = 4.0
height_m = 10.0

[input]
driver = "kvh1750"
transport = "file"
url = "raw.bin"
rate_hz = 1000.0
sensor = "kvh1750"

[alignment]
method = "differential"
duration_s = 60.0

[output.nmea2000]
enabled = true
interface = "virtual"
channel = "golden"
source_address = 77
""",
    },
}


def _gyroservice(*argv: str, cwd: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "gyroservice", *argv],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert done.returncode == 0, f"gyroservice {argv[0]} exited {done.returncode}:\n{done.stderr[-2000:]}"


@pytest.mark.parametrize("name", sorted(CASES))
def test_replay_bytes_match_the_golden_candump(tmp_path, name):
    case = CASES[name]
    _gyroservice("simulate", *case["simulate"], "--speed", "0", "-o", "raw.bin", cwd=tmp_path)
    config = tmp_path / "replay.toml"
    config.write_text(case["config"] + f'\n[status]\nsocket = "{tmp_path / "status.sock"}"\n')
    _gyroservice("replay", "raw.bin", "--config", str(config), "--out", "out.candump", cwd=tmp_path)
    got = (tmp_path / "out.candump").read_text()
    golden = GOLDEN_DIR / f"{name}.candump.gz"
    if os.environ.get("GYROSERVICE_REGOLDEN") == "1":
        golden.write_bytes(gzip.compress(got.encode(), mtime=0))
    want = gzip.decompress(golden.read_bytes()).decode()
    if got != want:
        diff = "".join(
            list(difflib.unified_diff(want.splitlines(True), got.splitlines(True), "golden", "replay", n=0))[
                :40
            ]
        )
        pytest.fail(
            f"{name}: the replay's NMEA 2000 bytes differ from tests/golden/{name}.candump.gz "
            f"({len(want.splitlines())} golden lines, {len(got.splitlines())} now):\n{diff}"
        )
    assert len(got.splitlines()) > 1000  # the replay published for most of its length

"""Broken driver plugins fail cleanly: a real ``gyroservice`` process with a third-party
distribution installed beside it (a dist-info and its module on PYTHONPATH). An options
validator or an ``__init__`` that raises is a config refusal (exit 78, the plugin and its
distribution named, no traceback) in check-config and in run alike; a driver that raises
while decoding is a supervised input restart with backoff, counted in the status, never a
crash; a plugin with a built-in's name is reachable only as ``"distribution:name"``."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from gyroservice.errors import ConfigError, exit_code
from tests.helpers.daemon_proc import wait_status
from tests.helpers.harness import write_config

DIST, VERSION = "bad-plugins", "0.1"
MODULE = "bad_plugins_mod"

PLUGIN_SOURCE = """
from pydantic import field_validator

from gyroservice.drivers import CanDriver, DriverOptions, StreamDriver
from gyroservice.samples import ImuBlock


class _Quiet(StreamDriver):
    def feed(self, data):
        return ImuBlock.empty()

    def reset(self):
        pass


class OptionsBugOptions(DriverOptions):
    gain: float | None = None

    @field_validator("gain")
    @classmethod
    def _gain(cls, v):
        raise RuntimeError("a bug in the gain validator")


class OptionsBug(_Quiet):
    name = "optbug"
    Options = OptionsBugOptions


class InitBug(_Quiet):
    name = "initbug"

    def __init__(self, rate_hz, options=None):
        super().__init__(rate_hz, options)
        raise RuntimeError("a bug in __init__")


class FeedBug(_Quiet):
    name = "feedbug"

    def feed(self, data):
        raise RuntimeError("a bug in feed")


class BadBlock(_Quiet):
    name = "badblock"

    def feed(self, data):
        return None  # not an ImuBlock


class FilterBug(CanDriver):
    name = "filterbug"

    def feed_can(self, messages):
        return ImuBlock.empty()

    def can_filters(self):
        raise RuntimeError("a bug in can_filters")

    def reset(self):
        pass


class Shadow(_Quiet):
    name = "kvh1750"

    def __init__(self, rate_hz, options=None):
        super().__init__(rate_hz, options)
        raise RuntimeError("the shadowing plugin was built")
"""


@pytest.fixture
def plugin_env(short_dir: Path) -> dict[str, str]:
    """The environment of a gyroservice process that sees the ``bad-plugins`` distribution."""
    site = short_dir / "site"
    info = site / f"{DIST.replace('-', '_')}-{VERSION}.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {DIST}\nVersion: {VERSION}\n")
    entries = {
        n: f"{MODULE}:{c}"
        for n, c in [
            ("optbug", "OptionsBug"),
            ("initbug", "InitBug"),
            ("feedbug", "FeedBug"),
            ("badblock", "BadBlock"),
            ("filterbug", "FilterBug"),
            ("kvh1750", "Shadow"),
        ]
    }
    (info / "entry_points.txt").write_text(
        "[gyroservice.drivers]\n" + "".join(f"{n} = {v}\n" for n, v in entries.items())
    )
    (site / f"{MODULE}.py").write_text(PLUGIN_SOURCE)
    path = os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env = dict(os.environ, PYTHONPATH=path, PYTHONUNBUFFERED="1")
    env.pop("NOTIFY_SOCKET", None)
    return env


def _config(d: Path, driver: str, table: str = "", transport: str = "file") -> Path:
    data = d / "imu.bin"
    data.write_bytes(os.urandom(4096))
    p = write_config(
        d,
        driver=driver,
        url=str(data),
        transport=transport,
        rate_hz=100.0,
        channel=f"pf-{uuid.uuid4().hex[:8]}",
        duration_s=5.0,
        extra=table,
        reconnect_initial_s=0.05,
        reconnect_max_s=0.4,
    )
    return p


def _gyroservice(
    env: dict[str, str], *args: str, timeout_s: float = 60.0
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "gyroservice", *args],
        check=False,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )


@pytest.mark.parametrize(
    ("driver", "table", "said"),
    [
        ("optbug", "[input.optbug]\ngain = 2.0\n", "RuntimeError: a bug in the gain validator"),
        ("initbug", "", "RuntimeError: a bug in __init__"),
        ("filterbug", "", "RuntimeError: a bug in can_filters"),
    ],
    ids=["options-validator", "init", "can-filters"],
)
@pytest.mark.parametrize("command", ["check-config", "run"])
def test_a_plugin_bug_at_config_time_is_exit_78_naming_the_plugin(
    short_dir, plugin_env, driver, table, said, command
):
    """check-config and run refuse the config as they refuse any bad config (run: 78;
    check-config: its code for a refused file argument), one message naming the driver, its
    target and its distribution, no traceback (the validator's bug used to be exit 1 +
    traceback; the ``__init__`` bug passed check-config, then run exited 70)."""
    cfg = _config(short_dir, driver, table, transport="can" if driver == "filterbug" else "file")
    args = ["check-config", str(cfg)] if command == "check-config" else ["run", "--config", str(cfg)]
    done = _gyroservice(plugin_env, *args)
    out = done.stdout + done.stderr
    refused = exit_code(ConfigError("refused"), config_is_argument=command == "check-config")
    assert refused == (78 if command == "run" else 2)
    assert done.returncode == refused, out
    assert "Traceback" not in out, out
    assert f"driver {driver!r} ({MODULE}:" in out and f"of {DIST} {VERSION}" in out, out
    assert said in out, out


@pytest.mark.parametrize(
    ("driver", "said"),
    [
        ("feedbug", "feed() raised RuntimeError: a bug in feed"),
        ("badblock", "feed() raised TypeError: returned NoneType, not an ImuBlock"),
    ],
)
def test_a_driver_that_raises_while_decoding_is_restarted_with_backoff(short_dir, plugin_env, driver, said):
    """A driver whose ``feed`` raises (no never-raise guard), or returns something that is
    not an ImuBlock (the engine would fail on it): the daemon stays up, logs the
    fault once naming the plugin, counts it in the status and reopens the input with the
    input's backoff (0.05 s doubling to 0.4 s here); SIGTERM still ends it with 0."""
    cfg = _config(short_dir, driver)
    sock = short_dir / "status.sock"
    proc = subprocess.Popen(
        [sys.executable, "-m", "gyroservice", "run", "--config", str(cfg)],
        env=plugin_env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        first = wait_status(sock, lambda s: s["driver_faults"] >= 2, proc=proc)
        t0 = time.monotonic()
        time.sleep(2.0)
        later = wait_status(sock, lambda s: True, proc=proc)
        elapsed_s = time.monotonic() - t0
        assert proc.poll() is None
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=10.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    err = proc.stderr.read() if proc.stderr else ""
    assert rc == 0, err
    assert "Traceback" not in err, err
    assert f"driver {driver!r} ({MODULE}:" in later["input_error"]
    assert f"of {DIST} {VERSION}: {said}" in later["input_error"]
    # supervised, not spinning: at the backoff's 0.4 s ceiling ~5 faults in 2 s (no backoff: hundreds)
    new_faults = later["driver_faults"] - first["driver_faults"]
    assert 1 <= new_faults <= 2 + elapsed_s / 0.4, (new_faults, elapsed_s)
    assert later["restarts"] >= later["driver_faults"]
    assert err.count(said) == 1, err  # logged once, then counted


def test_a_plugin_with_a_builtins_name_is_reachable_only_by_its_qualified_name(short_dir, plugin_env):
    """``driver = "kvh1750"`` is the built-in (the plugin named in the warning); the plugin is
    selected by ``"bad-plugins:kvh1750"`` (its ``__init__`` raises, so check-config names it);
    ``gyroservice drivers`` says which distribution each name comes from."""
    bare = _gyroservice(plugin_env, "check-config", str(_config(short_dir, "kvh1750")))
    assert bare.returncode == 0, bare.stderr
    assert "input:        kvh1750 over" in bare.stdout
    assert f"{DIST} {VERSION}" in bare.stderr and "select it as 'bad-plugins:kvh1750'" in bare.stderr
    qualified = _gyroservice(plugin_env, "check-config", str(_config(short_dir, "bad-plugins:kvh1750")))
    assert qualified.returncode == exit_code(ConfigError("refused"), config_is_argument=True), (
        qualified.stderr
    )
    assert "the shadowing plugin was built" in qualified.stderr and "Traceback" not in qualified.stderr
    listed = _gyroservice(plugin_env, "drivers", "--json")
    rows = json.loads(listed.stdout)
    kvh = [r for r in rows if r.get("name") == "kvh1750"]
    assert [r["distribution"].split()[0] for r in kvh] == ["gyroservice", DIST]
    assert kvh[1]["select_as"] == "bad-plugins:kvh1750"
    dist_of = {r["name"]: r["distribution"] for r in rows if "kind" in r}
    assert dist_of["feedbug"] == f"{DIST} {VERSION}" and dist_of["csv"].startswith("gyroservice ")
    text = _gyroservice(plugin_env, "drivers")
    line = next(ln for ln in text.stdout.splitlines() if ln.split()[0] == "feedbug")
    assert f"{DIST} {VERSION}" in line
    assert "select it as 'bad-plugins:kvh1750'" in text.stderr

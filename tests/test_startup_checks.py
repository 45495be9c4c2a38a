"""check-config makes exactly the checks ``run`` makes before it starts (one function,
:func:`gyroservice.daemon.preflight.check_startup`): over a list of hostile configs the
verdict of check-config (0 accepted, 2 refused) matches what ``run`` does at start (starts
and says READY, or exits 78), with the same key named. Bools take only ``true`` /
``false``; a control character in any path key is refused at validation, naming the key."""

from __future__ import annotations

import socket
import time
import uuid
from collections.abc import Callable
from pathlib import Path

import pytest

from gyroservice import cli
from tests.helpers.daemon_proc import DaemonProc, fog_config
from tests.test_config import BASE, to_toml, with_
from tests.test_config_hostile import CASES as HOSTILE_CASES
from tests.test_config_hostile import CFG

EX_CONFIG = 78
STARTED = "started"


def _toml_str(s: str) -> str:
    """A TOML basic string with every control character escaped (TOML allows none raw)."""
    body = "".join(
        f"\\u{ord(c):04x}" if ord(c) < 0x20 or ord(c) == 0x7F else c for c in s.replace("\\", "\\\\")
    )
    return '"' + body.replace('"', '\\"') + '"'


def _write(tmp: Path, d: dict, raw: dict[str, str] | None = None) -> Path:
    """Config ``d`` as TOML; ``raw``: dotted key -> a TOML value written as it is."""
    for i, dotted in enumerate(raw or {}):
        d = with_(d, dotted, f"@RAW{i}@")
    text = to_toml(d)
    for i, value in enumerate((raw or {}).values()):
        text = text.replace(f'"@RAW{i}@"', value)
    p = tmp / "gs.toml"
    p.write_text(text)
    return p


# ---------------------------------------------------------------- strict bools
BOOL_KEYS = [
    "output.nmea2000.enabled",
    "navigation.enabled",
    "recorder.enabled",
    "aiding.nmea2000.enabled",
    "stationarity.noise_limits",
    "output.nmea2000.append",
]


@pytest.mark.parametrize("key", BOOL_KEYS)
@pytest.mark.parametrize("value", ['"yes"', '"true"', "1", "0", '"off"'])
def test_a_bool_takes_only_true_or_false(tmp_path, capsys, key, value):
    cfg = _write(tmp_path, BASE, {key: value})
    assert cli.main(["check-config", str(cfg)]) == 2
    err = capsys.readouterr().err
    want = f"{key}: must be a valid boolean, true or false"
    assert any(ln.startswith(want) for ln in err.splitlines()), err


@pytest.mark.parametrize("key", ["navigation.enabled", "output.nmea2000.append"])
def test_a_bool_true_or_false_is_taken(tmp_path, key):
    from gyroservice.config import load_config

    for v in (True, False):
        cfg = load_config(_write(tmp_path, BASE, {key: "true" if v else "false"}))
        table, _, name = key.rpartition(".")
        obj = cfg
        for part in table.split("."):
            obj = getattr(obj, part)
        assert getattr(obj, name) is v


# ---------------------------------------------------------------- control characters in paths
def _with_path(key: str, enable: dict[str, object] | None = None):
    def make(tmp: Path, bad: str) -> Path:
        d = BASE
        for k, v in (enable or {}).items():
            d = with_(d, k, v)
        return _write(tmp, d, {key: _toml_str(str(tmp / f"x{bad}y"))})

    return make


PATH_KEYS = {
    "status.socket": _with_path("status.socket"),
    "output.nmea2000.log": _with_path("output.nmea2000.log"),
    "recorder.directory": _with_path("recorder.directory"),
    "input.url": _with_path("input.url"),
    "input.sensor": _with_path("input.sensor"),
    "output.nmea0183.url": _with_path("output.nmea0183.url", {"output.nmea0183.enabled": True}),
    "aiding.nmea0183.url": _with_path("aiding.nmea0183.url", {"aiding.nmea0183.enabled": True}),
    "input.can-imu.dbc": _with_path(
        "input.can-imu.dbc", {"input.driver": "can-imu", "input.transport": "can", "input.url": "x"}
    ),
}
CONTROL = ["\x00", "\n", "\r", "\t", "\x1b", "\x7f"]


@pytest.mark.parametrize("ch", CONTROL, ids=[f"U+{ord(c):04X}" for c in CONTROL])
@pytest.mark.parametrize("key", list(PATH_KEYS))
def test_a_control_character_in_a_path_is_refused_naming_the_key(tmp_path, capsys, key, ch):
    cfg = PATH_KEYS[key](tmp_path, ch)
    assert cli.main(["check-config", str(cfg)]) == 2
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    assert any(ln.startswith(f"{key}: ") and "control character" in ln for ln in err.splitlines()), err


# ---------------------------------------------------------------- check-config == run at start
def _channel() -> str:
    return f"sc-{uuid.uuid4().hex[:8]}"


class _Listener:
    def __init__(self, path: Path) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.bind(str(path))
        self.sock.listen(8)

    def close(self) -> None:
        self.sock.close()


def _fog(d: Path) -> Path:
    return fog_config(d, str(d / "no-tty"), channel=_channel())


def _edit(old: str, new: str) -> Callable[[Path], Path]:
    def make(d: Path) -> Path:
        cfg = _fog(d)
        text = cfg.read_text()
        assert old in text
        cfg.write_text(text.replace(old, new, 1))
        return cfg

    return make


def _append(extra: str) -> Callable[[Path], Path]:
    def make(d: Path) -> Path:
        cfg = _fog(d)
        cfg.write_text(cfg.read_text() + "\n" + extra)
        return cfg

    return make


def _socket_at(path: str) -> Callable[[Path], Path]:
    def make(d: Path) -> Path:
        return _edit(f'socket = "{d / "status.sock"}"', f"socket = {_toml_str(path)}")(d)

    return make


def _then(prepare: Callable[[Path], object], make: Callable[[Path], Path]) -> Callable[[Path], Path]:
    def both(d: Path) -> Path:
        prepare(d)
        return make(d)

    return both


def _foreign_log(d: Path) -> None:
    (d / "n2k.log").write_text("(1700000000.000000) can9 123#00\n")


def _foreign_recording(d: Path) -> None:
    (d / "rec").mkdir()
    (d / "rec" / "raw-20200101T000000.000000Z.bin").write_bytes(b"theirs")


def _plain_file(d: Path) -> None:
    (d / "plain").write_text("x")


LISTENERS: list[_Listener] = []


def _live_socket(d: Path) -> None:
    LISTENERS.append(_Listener(d / "status.sock"))


def _hostile(case_id: str) -> tuple[str, Callable[[Path], Path], str]:
    """A row of tests/test_config_hostile.py's table (its config file's own path as the key
    for the cases about the file itself)."""
    _, key, make = next(c for c in HOSTILE_CASES if c[0] == case_id)
    return case_id, make, key


#: one or two of each class in tests/test_config_hostile.py: numbers, types, sizes, unknown
#: keys, paths that are not what they must be, DBC and profile files, the config file itself
HOSTILE_SAMPLE = [
    "lat-nan",
    "baud-int64",
    "lat-string",
    "url-1MB",
    "unknown-key",
    "log-fifo",
    "log-symlink-file",
    "log-under-a-file",
    "recorder-dir-is-file",
    "dbc-text",
    "dbc-missing",
    "sensor-directory",
    "profile-arw-nan",
    "config-fifo",
    "config-nul",
    "config-deep-tables",
]


# (id, make(d) -> config path, key run and check-config must name, or None when accepted)
RUN_CASES: list[tuple[str, Callable[[Path], Path], str | None]] = [
    ("accepted", _fog, None),
    ("socket-nul", lambda d: _socket_at(f"{d}/a\x00b.sock")(d), "status.socket"),
    ("socket-newline", lambda d: _socket_at(f"{d}/a\nb.sock")(d), "status.socket"),
    ("socket-live-foreign", _then(_live_socket, _fog), "status.socket"),
    ("socket-is-a-regular-file", _then(lambda d: (d / "status.sock").write_text("x"), _fog), "status.socket"),
    (
        "socket-parent-is-a-file",
        _then(_plain_file, lambda d: _socket_at(f"{d}/plain/s.sock")(d)),
        "status.socket",
    ),
    (
        "socket-stale-is-fine",
        _then(lambda d: socket.socket(socket.AF_UNIX).bind(str(d / "status.sock")), _fog),
        None,
    ),
    (
        "log-foreign",
        _then(_foreign_log, _edit("bitrate = 250000\n", 'bitrate = 250000\nlog = "n2k.log"\n')),
        "output.nmea2000.log",
    ),
    (
        "log-foreign-append",
        _then(
            _foreign_log, _edit("bitrate = 250000\n", 'bitrate = 250000\nlog = "n2k.log"\nappend = true\n')
        ),
        None,
    ),
    (
        "recorder-foreign",
        _then(_foreign_recording, _append('[recorder]\nenabled = true\ndirectory = "rec"\n')),
        "recorder.directory",
    ),
    ("bool-yes", _edit("enabled = true", 'enabled = "yes"'), "output.nmea2000.enabled"),
    ("bool-one", _append("[navigation]\nenabled = 1\n"), "navigation.enabled"),
    (
        "log-escape-char",
        _edit("bitrate = 250000\n", 'bitrate = 250000\nlog = "n2k\\u001b.log"\n'),
        "output.nmea2000.log",
    ),
    *(_hostile(c) for c in HOSTILE_SAMPLE),
]


def _run_at_start(cfg: Path, d: Path, timeout_s: float = 30.0) -> tuple[int | str, str]:
    """``run``'s outcome at start: STARTED once it says READY=1 (then stopped), else its exit."""
    p = DaemonProc(cfg, d)
    try:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and p.proc.poll() is None and not p.notes.times("READY=1"):
            time.sleep(0.02)
        if p.proc.poll() is None and p.notes.times("READY=1"):
            p.proc.terminate()
            p.wait(10.0)
            return STARTED, p.stderr
        rc = p.wait(1.0)
        return rc, p.stderr
    finally:
        p.close()


@pytest.mark.parametrize("case_id,make,key", RUN_CASES, ids=[c[0] for c in RUN_CASES])
def test_check_config_says_what_run_does_at_start(short_dir, capsys, case_id, make, key):
    try:
        cfg = make(short_dir)
        rc_check = cli.main(["check-config", str(cfg)])
        err_check = capsys.readouterr().err
        rc_run, err_run = _run_at_start(cfg, short_dir)
    finally:
        while LISTENERS:
            LISTENERS.pop().close()
    assert {0: STARTED, 2: EX_CONFIG}.get(rc_check) == rc_run, (rc_check, rc_run, err_check, err_run[-3000:])
    assert "Traceback" not in err_check + err_run
    if key is None:
        assert rc_run == STARTED, err_run[-3000:]
    else:
        assert rc_run == EX_CONFIG, err_run[-3000:]
        named = f"{cfg}: " if key == CFG else f"{key}: "
        assert any(ln.startswith(named) for ln in err_check.splitlines()), err_check
        assert named in err_run, err_run[-3000:]

"""A new output is a one-file change: this file defines one (a second NMEA 0183 port, THS
and HDT written to a plain file), registers it under ``[output.nmea0183_file]`` and shows
the config validating its table and the daemon building it, feeding it every solution
with the one integrity verdict, polling it and reopening it after a failure, through the
same loop as the built-in outputs. Nothing outside this file knows it exists."""

from __future__ import annotations

import asyncio
import math

import pytest
from pydantic import BaseModel, ConfigDict

from gyroservice.config import ConfigError, load_config
from gyroservice.daemon.service import GyroService
from gyroservice.earth import Site
from gyroservice.integrity import Integrity
from gyroservice.output.base import Output, Snapshot
from gyroservice.output.registry import (
    BUILTIN_SECTIONS,
    OutputKind,
    output_kinds,
    register_output,
    unregister_output,
)
from gyroservice.sim import ImuErrors, Pose, simulate_static
from gyroservice.wire import nmea0183
from tests.helpers.harness import write_config

SECTION = "nmea0183_file"


class FileOptions(BaseModel):
    """``[output.nmea0183_file]``."""

    model_config = ConfigDict(extra="forbid")
    enabled: bool = False
    path: str = ""
    period_s: float = 0.2
    #: how many polls fail before the first write succeeds (to show the reopen)
    fail_polls: int = 0


class FileOutput:
    """THS + HDT every ``period_s`` appended to a file."""

    def __init__(self, opts: FileOptions) -> None:
        self.label = f"NMEA 0183 file {opts.path}"
        self.opts = opts
        self.updates: list[tuple[Snapshot, Integrity]] = []
        self.reopens = 0
        self.closed = False
        self._fail_left = opts.fail_polls
        self._next_s: float | None = None
        self._snapshot: Snapshot | None = None
        self._integrity: Integrity | None = None

    def update(self, snapshot: Snapshot, integrity: Integrity) -> None:
        self.updates.append((snapshot, integrity))
        self._snapshot, self._integrity = snapshot, integrity

    def poll(self, now_s: float) -> int:
        if self._next_s is not None and now_s < self._next_s:
            return 0
        self._next_s = now_s + self.opts.period_s
        if self._fail_left > 0:
            self._fail_left -= 1
            return 0
        if self._snapshot is None or self._integrity is None:
            return 0
        heading = self._snapshot.heading_rad if self._integrity.heading_out else None
        text = nmea0183.ths(heading, estimated=self._integrity.estimated) + nmea0183.hdt(heading)
        with open(self.opts.path, "a", encoding="ascii") as f:
            f.write(text)
        return len(text)

    def next_due_s(self) -> float | None:
        return self._next_s

    @property
    def in_failure(self) -> bool:
        return self._fail_left > 0

    def reopen(self) -> bool:
        self.reopens += 1
        return True

    def close(self) -> None:
        self.closed = True


def _build(cfg, opts: FileOptions) -> FileOutput | None:
    return FileOutput(opts) if opts.enabled else None


@pytest.fixture
def registered():
    kind = register_output(OutputKind(SECTION, _build, options=FileOptions))
    yield kind
    unregister_output(SECTION)


def _config(tmp_path, table: str):
    return write_config(
        tmp_path,
        driver="fog100",
        url="/nonexistent",
        rate_hz=100.0,
        channel="registry",
        duration_s=5.0,
        n2k_enabled=False,
        extra=f"[output.{SECTION}]\n{table}",
    )


def test_the_new_output_is_built_fed_polled_and_reopened(tmp_path, registered):
    out_path = tmp_path / "aux.nmea"
    cfg = load_config(
        _config(tmp_path, f'enabled = true\npath = "{out_path}"\nperiod_s = 0.01\nfail_polls = 5\n')
    )
    svc = GyroService(cfg, status_socket=False, install_signals=False)
    svc.build_outputs()
    out = svc.outputs[SECTION]
    assert isinstance(out, FileOutput) and isinstance(out, Output)
    pose = Pose(Site.from_deg(45, 7, 100), 0.0, 0.0, math.radians(30.0))
    for b in simulate_static(pose, ImuErrors.from_profile(cfg.sensor_profile, None), 100.0, 8.0, block_s=0.5):
        svc.pipeline.process(b)
        svc.deliver()
    # fed every solution with the verdict the status shows
    assert len(out.updates) == 16
    assert out.updates[0][1].verdict.value == "invalid" and out.updates[-1][1] is svc.integrity
    assert svc.integrity.heading_out and svc.status_dict()["ths_mode"] in ("A", "E")

    async def poll_a_while():
        task = asyncio.create_task(svc.poll_task())
        await asyncio.sleep(0.3)
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task

    svc.cfg.input.reconnect_initial_s = 0.01  # reopen soon after the failure
    asyncio.run(poll_a_while())
    assert out.reopens >= 1  # in failure after the first polls: reopened by the daemon's loop
    lines = out_path.read_text(encoding="ascii").splitlines()
    ths = [nmea0183.parse_sentence(ln) for ln in lines if ln.startswith("$HETHS")]
    assert ths and all(f[2] == svc.status_dict()["ths_mode"] for f in ths)
    heading_deg = float(ths[-1][1])
    assert abs((heading_deg - 30.0 + 180.0) % 360.0 - 180.0) < 5.0
    svc.outputs.close()
    assert out.closed


def test_a_disabled_new_output_is_not_built(tmp_path, registered):
    svc = GyroService(
        load_config(_config(tmp_path, "enabled = false\n")), status_socket=False, install_signals=False
    )
    svc.build_outputs()
    assert SECTION not in svc.outputs


def test_the_table_is_validated_by_the_outputs_model(tmp_path, registered):
    with pytest.raises(ConfigError, match=r"nmea0183_file: .*perod_s"):
        load_config(_config(tmp_path, "perod_s = 1.0\n"))


def test_an_unregistered_table_is_an_unknown_key(tmp_path):
    with pytest.raises(ConfigError, match=r"output\.nmea0183_file: unknown key"):
        load_config(_config(tmp_path, "enabled = true\n"))


def test_a_taken_section_is_refused(registered):
    for section in (*BUILTIN_SECTIONS, SECTION):
        with pytest.raises(ValueError, match="already registered"):
            register_output(OutputKind(section, _build, options=FileOptions))
    with pytest.raises(ValueError, match="built in"):
        unregister_output("nmea2000")
    assert list(output_kinds())[:2] == list(BUILTIN_SECTIONS)


def test_a_section_name_must_be_a_table_name():
    with pytest.raises(ValueError, match="lower-case identifier"):
        OutputKind("Aux-Port", _build)

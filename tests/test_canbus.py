"""gyroservice.canbus: one can.Bus per CAN channel, fanned out to the publisher, the aiding
reader and the CAN IMU input; and the daemon opening one bus for a channel all three use."""

from __future__ import annotations

import asyncio
import math
import sys
import tempfile
import threading
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
import pytest

from gyroservice import canbus
from gyroservice.canbus import CanHub, matches
from gyroservice.wire import nmea2000 as n2k
from tests.helpers.aiding import frame

AIDING_129026 = (0x09F80203, "FFFCE151F600FFFF")  # COG & SOG rapid, true COG, from source 3
FOREIGN_127250 = (0x09F11201, "012B54FF7FFF7FFC")  # another compass' heading, from source 1
PGN_129026 = [{"can_id": 129026 << 8, "can_mask": 0x3FFFF << 8, "extended": True}]


def _chan() -> str:
    return f"hub-{uuid.uuid4().hex[:8]}"


def _msg(spec: tuple[int, str]) -> can.Message:
    return frame(spec[0], spec[1])


def wait_for(pred: Callable[[], object], timeout_s: float = 10.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return bool(pred())


class CountBuses:
    """can.Bus replaced by a counter of the buses gyroservice's own modules open, by channel
    (a test's senders and the simulator's emitter are not counted)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.real = can.Bus
        self.opened: dict[str, int] = {}
        monkeypatch.setattr(can, "Bus", self)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        caller = sys._getframe(1).f_globals.get("__name__", "")
        if caller.startswith("gyroservice.") and not caller.startswith("gyroservice.sim"):
            ch = str(kwargs.get("channel"))
            self.opened[ch] = self.opened.get(ch, 0) + 1
        return self.real(*args, **kwargs)


# ---------------------------------------------------------------- the hub on its own
def test_matches_is_python_cans_filter_rule() -> None:
    m = _msg(AIDING_129026)
    assert matches(None, m) and matches([], m)
    assert matches(PGN_129026, m) and not matches(PGN_129026, _msg(FOREIGN_127250))
    assert not matches([{"can_id": 0x09F80203, "can_mask": 0x1FFFFFFF, "extended": False}], m)
    assert matches([{"can_id": 0x09F80203, "can_mask": 0x1FFFFFFF}], m)


def test_without_a_loop_one_bus_fans_out_filtered_and_bounded(monkeypatch: pytest.MonkeyPatch) -> None:
    count = CountBuses(monkeypatch)
    ch = _chan()
    hub = CanHub()
    everything = hub.attach("virtual", ch, 250000, name="publisher", max_frames=3)
    aiding = hub.attach("virtual", ch, 250000, name="aiding", filters=PGN_129026)
    everything.open()
    aiding.open()
    assert count.opened == {ch: 1} and everything.bus is aiding.bus and everything.shared
    assert hub.channels() == {f"virtual:{ch}": ["publisher", "aiding"]}
    tx = count.real(interface="virtual", channel=ch)
    try:
        for spec in (AIDING_129026, FOREIGN_127250, AIDING_129026, FOREIGN_127250, AIDING_129026):
            tx.send(_msg(spec))
        # a frame sent before a read is seen at that read (no thread in between)
        got = aiding.get(0.0, 100)
        assert [m.arbitration_id for m in got] == [AIDING_129026[0]] * 3
        # the queue of 3 kept the first three frames and counted the two it had no room for
        assert [m.arbitration_id for m in everything.get(0.0, 100)] == [
            AIDING_129026[0],
            FOREIGN_127250[0],
            AIDING_129026[0],
        ]
        assert everything.dropped == 2 and aiding.dropped == 0
        # sending goes on the one bus
        aiding.send(_msg(FOREIGN_127250))
        echoed = tx.recv(1.0)
        assert echoed is not None and echoed.arbitration_id == FOREIGN_127250[0]
    finally:
        tx.shutdown()
        everything.close()
        assert aiding.bus is not None  # the other user still has it
        aiding.close()
    assert hub.channels() == {}


def test_a_sole_user_gets_its_filters_on_the_bus_a_shared_bus_their_union() -> None:
    hub = CanHub()
    ch = _chan()
    imu = hub.attach(
        "virtual", ch, 250000, name="imu", filters=[{"can_id": 0x310, "can_mask": 0x7FC, "extended": False}]
    )
    imu.open()
    bus: Any = imu.bus
    assert bus.filters == [{"can_id": 0x310, "can_mask": 0x7FC, "extended": False}]
    aiding = hub.attach("virtual", ch, 250000, name="aiding", filters=PGN_129026)
    assert len(bus.filters) == 2  # both users' ids, each tap filtering its own in software
    pub = hub.attach("virtual", ch, 250000, name="publisher")
    assert bus.filters is None  # the publisher takes everything
    pub.close()
    aiding.close()
    assert bus.filters == [{"can_id": 0x310, "can_mask": 0x7FC, "extended": False}]
    imu.close()


class _FailingBus:
    """Wraps a bus whose next recv raises ``exc`` (once)."""

    def __init__(self, bus: Any, exc: BaseException | None) -> None:
        self.bus, self.exc = bus, exc

    def recv(self, timeout: float | None = None) -> Any:
        exc, self.exc = self.exc, None
        if exc is not None:
            raise exc
        return self.bus.recv(timeout)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.bus, name)


def test_receive_errors_are_reports_link_down_keeps_the_bus_a_failure_reopens_it_once(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    count = CountBuses(monkeypatch)
    ch = _chan()
    hub = CanHub()
    errors: list[BaseException] = []
    a = hub.attach("virtual", ch, 250000, name="a", on_error=errors.append)
    b = hub.attach("virtual", ch, 250000, name="b")
    a.open()
    entry: Any = a._channel
    down = can.CanOperationError("Network is down", error_code=100)  # ENETDOWN
    entry.bus = _FailingBus(entry.bus, down)
    assert a.get(0.0, 10) == [] and b.take_error() is down and errors == [down]
    assert a.failed is None and b.reopen() and count.opened == {ch: 1}  # kept: healthy and shared
    gone = can.CanOperationError("No such device", error_code=19)
    entry.bus = _FailingBus(entry.bus, gone)
    b.get(0.0, 10)
    assert a.failed is gone and b.take_error() is gone and errors == [down, gone]
    assert a.reopen() and b.reopen() and count.opened == {ch: 2}  # reopened once for both
    assert a.failed is None and a.bus is b.bus
    a.close()
    assert b.reopen() and count.opened == {ch: 3}  # a sole user's reopen reopens
    b.close()


def test_with_a_loop_the_notifier_delivers_on_the_loop_and_errors_never_reach_it() -> None:
    """python-can's Notifier with ``loop=``: the virtual bus has no file descriptor, so a
    Notifier thread reads it and hands every frame to the loop; a receive error is reported
    to the taps, not raised in the loop (whose exception handler would end the daemon)."""
    ch = _chan()
    loop_errors: list[dict[str, Any]] = []

    async def main() -> None:
        loop = asyncio.get_running_loop()
        loop.set_exception_handler(lambda _loop, ctx: loop_errors.append(ctx))
        hub = CanHub(loop)
        seen: list[tuple[int, int]] = []
        reported: list[BaseException] = []
        hub.attach(
            "virtual",
            ch,
            250000,
            name="aiding",
            filters=PGN_129026,
            on_frame=lambda m: seen.append((threading.get_ident(), m.arbitration_id)),
            on_error=reported.append,
        )
        imu = hub.attach("virtual", ch, 250000, name="imu")
        await loop.run_in_executor(None, imu.open)  # opened off the loop, read on it
        tx = can.Bus(interface="virtual", channel=ch)
        try:
            for spec in (FOREIGN_127250, AIDING_129026):
                tx.send(_msg(spec))
            got = await loop.run_in_executor(None, imu.get, 2.0, 10)
            while len(got) < 2:
                got += await loop.run_in_executor(None, imu.get, 2.0, 10)
            for _ in range(100):
                if seen:
                    break
                await asyncio.sleep(0.01)
            assert seen == [(threading.get_ident(), AIDING_129026[0])]
            assert [m.arbitration_id for m in got] == [FOREIGN_127250[0], AIDING_129026[0]]
            entry: Any = imu._channel
            entry.notifier.stop(0.5)  # swap in a failing bus under a new Notifier
            entry.notifier = None
            entry.bus = _FailingBus(entry.bus, can.CanOperationError("No such device", error_code=19))
            entry._start_notifier(entry.generation)
            for _ in range(100):
                if reported:
                    break
                await asyncio.sleep(0.01)
            assert [getattr(e, "error_code", None) for e in reported] == [19] and imu.failed is reported[0]
            assert await loop.run_in_executor(None, imu.reopen) and imu.failed is None
            tx.send(_msg(AIDING_129026))
            for _ in range(200):
                if len(seen) == 2:
                    break
                await asyncio.sleep(0.01)
            assert len(seen) == 2  # the reopened bus reaches the listeners again
        finally:
            tx.shutdown()
            hub.close()

    asyncio.run(main())
    assert loop_errors == []


# ---------------------------------------------------------------- the daemon: one bus per channel
def test_daemon_opens_one_bus_for_imu_output_and_aiding_on_one_channel(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The CAN IMU, the NMEA 2000 output and the NMEA 2000 aiding reader on one channel: one
    can.Bus (three on main: the input's, the publisher's and the aiding reader's). A third
    party's aiding frames still reach the aiding reader, its ISO request for 126996 is still
    answered, the IMU's frames reach the driver and nothing else does."""
    from gyroservice.config import load_config
    from gyroservice.earth import Site
    from gyroservice.sim.imu import ImuErrors, Pose, simulate_static
    from gyroservice.sim.stream import emit
    from tests.helpers.harness import DaemonThread, write_config

    count = CountBuses(monkeypatch)
    d = Path(tempfile.mkdtemp(prefix="gshub-", dir="/tmp"))
    ch = _chan()
    path = write_config(
        d,
        driver="can-imu",
        transport="can",
        url="",
        rate_hz=100.0,
        channel=ch,
        duration_s=5.0,
        level="WARNING",
        extra="[aiding]\nlost_after_s = 600\n[aiding.nmea2000]\nenabled = true\n",
    )
    path.write_text(
        path.read_text()
        .replace('url = ""\n', "")
        .replace(
            "[alignment]",
            f'[input.can]\ninterface = "virtual"\nchannel = "{ch}"\nbitrate = 250000\n\n[alignment]',
        )
    )
    cfg = load_config(path)
    pose = Pose(Site.from_deg(45, 7, 100), 0.0, 0.0, math.radians(40.0))
    blocks = simulate_static(pose, ImuErrors(), 100.0, 60, block_s=0.1)
    stop = threading.Event()
    daemon = DaemonThread(cfg, status_socket=False)
    svc = daemon.service
    imu_tx = count.real(interface="virtual", channel=ch)
    other = count.real(interface="virtual", channel=ch)
    answers: list[can.Message] = []
    try:
        assert wait_for(lambda: svc.connected and svc.status_dict()["aiding"]["nmea2000"]["connected"])
        sender = threading.Thread(
            target=lambda: emit(blocks, "can-imu", 100.0, bus=imu_tx, speed=5.0, stop=stop), daemon=True
        )
        sender.start()
        assert wait_for(lambda: svc.status_dict()["samples"] > 100)
        assert wait_for(lambda: svc.publisher.claimer.can_send)  # a request before the claim is not answered
        sa = svc.publisher.source_address
        for _ in range(3):
            other.send(_msg(AIDING_129026))
            other.send(_msg(FOREIGN_127250))
        other.send(n2k.to_can_message(n2k.encode_iso_request(126996, source=0x50)))
        end = time.monotonic() + 10
        while time.monotonic() < end and not any(
            (m.arbitration_id >> 8) & 0x3FFFF == 126996 for m in answers
        ):
            m = other.recv(0.1)
            if m is not None:
                answers.append(m)
        assert wait_for(lambda: svc.status_dict()["aiding"]["nmea2000"]["received"].get("n2k:129026") == 3), (
            svc.status_dict()["aiding"]
        )
        st = svc.status_dict()
    finally:
        stop.set()
        code = daemon.stop()
        imu_tx.shutdown()
        other.shutdown()
    assert code == 0
    assert count.opened == {ch: 1}, count.opened
    product = [m for m in answers if (m.arbitration_id >> 8) & 0x3FFFF == 126996]
    assert product and all(m.arbitration_id & 0xFF == sa for m in product), sorted(
        {(m.arbitration_id >> 8) & 0x3FFFF for m in answers}
    )
    assert st["aiding"]["nmea2000"]["rejected"] == {}
    assert st["frames_ok"] > 0 and svc.pipeline.driver.stats.flags.get("foreign_id", 0) == 0
    assert st["rejects"] == {}


def test_reload_and_stop_leave_no_bus_open(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every tap closes with its user: a reload closes the channel's one bus and opens one
    again; after the daemon stops, the hub holds no channel."""
    from gyroservice.config import load_config
    from tests.helpers.harness import DaemonThread, write_config

    count = CountBuses(monkeypatch)
    d = Path(tempfile.mkdtemp(prefix="gshub-", dir="/tmp"))
    ch = _chan()
    cfg = load_config(
        write_config(
            d,
            driver="fog100",
            url="/nonexistent",
            rate_hz=100.0,
            channel=ch,
            duration_s=5.0,
            level="WARNING",
            extra="[aiding.nmea2000]\nenabled = true\n",
        )
    )
    daemon = DaemonThread(cfg, status_socket=False)
    svc: Any = daemon.service
    users = {f"virtual:{ch}": ["NMEA 2000 publisher", "NMEA 2000 aiding"]}

    def ready() -> bool:
        return (
            svc.state.loop is not None
            and svc.canbus is not None
            and svc.status_dict()["aiding"].get("nmea2000", {}).get("connected", False)
        )

    try:
        assert wait_for(ready)
        hub = svc.canbus
        assert hub.channels() == users and count.opened == {ch: 1}
        assert asyncio.run_coroutine_threadsafe(svc.reload(), svc.state.loop).result(10.0)
        assert wait_for(ready)
        assert svc.canbus is hub and hub.channels() == users and count.opened == {ch: 2}
    finally:
        assert daemon.stop() == 0
    assert hub.channels() == {} and svc.canbus is None


def test_the_hub_imports_nothing_of_the_project() -> None:
    # the hub imports python-can and the standard library only: the publisher (output/), the
    # aiding reader (aiding/) and the input (daemon/) all sit above it
    import ast

    tree = ast.parse(Path(canbus.__file__).read_text())
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module} | {
        a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names
    }
    assert not any(m.startswith("gyroservice") for m in imported) and not [
        n for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.level
    ]

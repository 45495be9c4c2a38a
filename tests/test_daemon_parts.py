"""The daemon split by job: the lifecycle (service.py) holds its state in a few objects, the
outputs' loop reopens a failed output with a doubling backoff, the input's link survives a
reload with its reconnect count, the rate meter counts samples per second of loop time."""

from __future__ import annotations

import ast
import asyncio
import inspect
from types import SimpleNamespace

from gyroservice.daemon import service
from gyroservice.daemon.input import InputLink, RateMeter
from gyroservice.daemon.outputs import POLL_PERIOD_S, Outputs
from gyroservice.integrity import Integrity
from gyroservice.snapshot import Snapshot


def test_the_service_init_makes_few_assignments() -> None:
    tree = ast.parse(inspect.getsource(service.GyroService.__init__).strip())
    assigned = [
        t
        for node in ast.walk(tree)
        if isinstance(node, (ast.Assign, ast.AnnAssign))
        for t in (node.targets if isinstance(node, ast.Assign) else [node.target])
    ]
    assert len(assigned) <= 10, [ast.unparse(t) for t in assigned]


class _Failing:
    """An output in failure whose reopen fails ``fails`` times, then works."""

    def __init__(self, fails: int, in_failure: bool = True) -> None:
        self.fails = fails
        self.in_failure = in_failure
        self.reopened_at_s: list[float] = []
        self.polls = 0

    def update(self, snapshot: Snapshot, integrity: Integrity) -> None:
        pass

    def poll(self, now_s: float) -> int:
        self.polls += 1
        return 0

    def reopen(self) -> bool:
        self.reopened_at_s.append(asyncio.get_running_loop().time())
        ok = len(self.reopened_at_s) > self.fails
        self.in_failure = not ok
        return ok

    def close(self) -> None:
        pass


def test_a_failed_output_is_reopened_with_a_doubling_backoff() -> None:
    out, healthy = _Failing(fails=2), _Failing(fails=0, in_failure=False)
    outputs = Outputs({"nmea2000": out, "nmea0183": healthy})  # type: ignore[dict-item]  # duck-typed
    outputs.build(SimpleNamespace(output=SimpleNamespace(plugins={})))  # the injected ones, nothing else
    assert list(outputs) == ["nmea2000", "nmea0183"]
    ticks: list[float] = []
    initial_s, max_s = 0.05, 0.4

    async def run() -> float:
        t0 = asyncio.get_running_loop().time()
        task = asyncio.create_task(outputs.poll_task(initial_s, max_s, ticks.append))
        while not out.reopened_at_s or out.in_failure:
            await asyncio.sleep(0.01)
            assert asyncio.get_running_loop().time() - t0 < 5.0
        task.cancel()
        return t0

    t0 = asyncio.run(run())
    t = out.reopened_at_s
    assert len(t) == 3 and not out.in_failure
    assert t[0] - t0 >= initial_s - 1e-3
    assert t[1] - t[0] >= 2 * initial_s - 1e-3  # the first reopen failed: the wait doubles
    assert t[2] - t[1] >= 4 * initial_s - 1e-3
    assert ticks and out.polls >= 3 and healthy.polls >= 3  # the input's tick, every output's poll
    assert healthy.reopened_at_s == []  # an output not in failure is left alone


class _Paced(_Failing):
    """A healthy output due every ``period_s`` (``next_due_s``), counting its polls."""

    def __init__(self, period_s: float) -> None:
        super().__init__(fails=0, in_failure=False)
        self.period_s, self.next_s = period_s, 0.0

    def next_due_s(self) -> float:
        return self.next_s

    def poll(self, now_s: float) -> int:
        self.polls += 1
        if now_s >= self.next_s:
            self.next_s = now_s + self.period_s
        return 0


def test_a_fast_output_does_not_make_the_watches_and_slow_outputs_fast() -> None:
    """An output due at 100 Hz (TSS1) wakes the poll task 100 times a second; the input's
    watches and the alerts (``on_tick``) and an output due at 2 Hz still go at most once per
    poll period (20 Hz), not at every round."""
    fast, slow = _Paced(0.01), _Paced(0.5)
    outputs = Outputs({"nmea2000": slow, "nmea0183": fast})  # type: ignore[dict-item]  # duck-typed
    outputs.build(SimpleNamespace(output=SimpleNamespace(plugins={})))
    ticks: list[float] = []
    run_s = 1.0

    async def run() -> None:
        task = asyncio.create_task(outputs.poll_task(0.05, 0.4, ticks.append))
        await asyncio.sleep(run_s)
        task.cancel()

    asyncio.run(run())
    assert fast.polls >= 50  # the fast one went at its rate (loaded machines: at least half)
    assert len(ticks) <= run_s / POLL_PERIOD_S + 2, len(ticks)
    assert slow.polls <= run_s / POLL_PERIOD_S + 2, slow.polls
    assert ticks and slow.polls >= 5  # both still went (the watches at the poll period)


def test_a_reload_resets_the_link_but_keeps_counting_reconnects() -> None:
    link = InputLink(connected=True, error="gone", reconnects=3, last_input_s=1.0, silent_since_s=0.5)
    link.rate.add(10, 0.0)
    link.reset()
    assert (link.connected, link.error, link.reconnects, link.last_input_s, link.silent_since_s) == (
        False,
        None,
        3,
        None,
        None,
    )
    assert link.rate.rate_hz is None


def test_the_silence_is_dated_from_its_start() -> None:
    link = InputLink(silent_since_s=10.0)
    silence = link.silence(12.5)
    assert silence is not None
    silent_s, since = silence
    assert silent_s == 2.5 and since.endswith("Z")
    assert InputLink().silence(12.5) is None


def test_the_rate_meter_counts_samples_per_second_after_the_first_read() -> None:
    rate = RateMeter(interval_s=1.0)
    assert rate.rate_hz is None
    rate.add(500, 0.0)  # the first read opens the interval (a backlog is not a rate)
    rate.add(50, 0.5)
    assert rate.rate_hz == 100.0  # over the part seen so far
    rate.add(50, 1.0)
    assert rate.rate_hz == 100.0
    rate.tick(2.5)  # an interval with nothing in it
    assert rate.rate_hz == 0.0

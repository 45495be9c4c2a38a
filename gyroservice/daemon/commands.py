"""Replaying a recorded raw log through the daemon's pipeline: :func:`replay`.

``gyroservice replay`` (:mod:`gyroservice.cli.replay`) runs it and prints its result; the
tests and benchmarks call it directly.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator
from typing import TYPE_CHECKING, Any

from ..integrity import Integrity, IntegrityRule

if TYPE_CHECKING:
    import can

    from ..aiding.inputs import ReplayedAiding
    from ..engine.pipeline import Pipeline
    from ..output.base import Output
    from ..output.publisher import Nmea2000Publisher
    from ..snapshot import Snapshot
    from .alerts import AlertMonitor
    from .state_keeper import StateKeeper

REPLAY_CHUNK = 1 << 20  # bytes parsed per driver call (the vectorised batch path)
REPLAY_CAN_BATCH = 4096  # frames fed at once when not publishing
REPLAY_STEP_S = 0.05  # data time per pipeline step while publishing: the live poll period


def replay(
    cfg: Any,
    log_path: str,
    *,
    out: str | None = None,
    publish: bool = True,
    chunk: int = REPLAY_CHUNK,
    skipped: dict[str, int] | None = None,
    aiding: str | None = None,
    aiding_skipped: dict[str, int] | None = None,
    state_dir: str | None = None,
) -> tuple[Pipeline, Nmea2000Publisher | None]:
    """Run the daemon pipeline over a recorded raw log as fast as it goes.

    Stream drivers read the raw bytes; CAN drivers read candump -L lines. NMEA 2000 is
    published to the configured interface, or with ``out`` only to that candump file
    (no bus; lines carry the configured channel name). The publisher is driven by the
    data clock (``now`` = time of the last sample fed + one sample period, i.e. the
    data time covered so far), so the output has the rates of a live run.
    Returns ``(pipeline, publisher_or_None)``.

    Stream logs are parsed ``chunk`` bytes at a time (one vectorised driver call) and
    each block goes through the pipeline at once. With a publisher the output is what
    steps of ``REPLAY_STEP_S`` of data would give, each followed by a poll at the data
    time (:meth:`Pipeline.process_stepped` replays the state after every step from the
    pipeline's record of its window ends); polls that cannot send are skipped.

    The log must be a regular file (:class:`~gyroservice.safe_io.UnsafeFileError`, an
    OSError, names what it is otherwise). candump lines are read at most
    ``candump.MAX_LINE_BYTES`` at a time: memory stays bounded whatever the file holds.
    Skipped lines are counted in ``skipped`` (if given): ``too_long``, ``malformed``.

    ``aiding``: the aiding log of the same session (``aiding-*.log``, docs/guide/aiding.md): its
    frames and sentences reach ``Pipeline.aid`` through the live path, stamped with their
    logged data time, once the pipeline has processed the sample at that time (a stream
    log's blocks are cut there). The replay's aiding counters are ``pipe.replayed_aiding``;
    the log's skipped lines are counted in ``aiding_skipped``.

    ``state_dir``: the hot start's state directory, read at the start and written as ``run``
    does (every good solution, rate-bounded, and at the end), on the data clock
    (:mod:`gyroservice.daemon.state_keeper`): replaying a second recording with the state the
    first left is the daemon restarting.
    """
    from ..drivers import make_driver
    from ..engine.options import EngineOptions
    from ..engine.pipeline import Pipeline

    pipe = Pipeline(
        EngineOptions.from_config(cfg),
        driver=make_driver(cfg.input.driver, float(cfg.input.rate_hz), cfg.input.driver_options),
    )
    keeper = None
    if state_dir is not None:
        from .state_keeper import StateKeeper

        keeper = StateKeeper(cfg, directory=state_dir, data=True, create=True)
        keeper.arm(pipe)
    aid = None
    if aiding is not None:
        from ..aiding.inputs import ReplayedAiding, read_aiding_log

        aid = ReplayedAiding(
            pipe,
            read_aiding_log(aiding, aiding_skipped),
            channel=cfg.output.nmea2000.channel,
            max_speed_mps=cfg.aiding.max_speed_mps,
            max_rate_hz=cfg.aiding.max_rate_hz,
        )
        pipe.replayed_aiding = aid
    pub: Nmea2000Publisher | None = None
    n = cfg.output.nmea2000
    if publish and (n.enabled or out):
        from ..output.publisher import publisher_from_config

        t_ref = [0.0]
        pub = publisher_from_config(cfg, to_file=out or None, wall_clock=lambda: t_ref[0])
    files: dict[str, Output] = {}
    alerts: AlertMonitor | None = None
    if publish:
        from ..output.registry import OutputOptionsError, file_outputs
        from .alerts import replay_alerts

        try:  # every output whose url is a file:, on the same data clock
            files = file_outputs(cfg)
        except OutputOptionsError as exc:
            raise OSError(f"{exc.key}: {exc}") from exc
        alerts = replay_alerts(cfg, files)  # the 0183 file's alert sentences, on the data clock
    publishing = pub is not None or bool(files)

    dt = 1.0 / pipe.rate_hz
    # the daemon's integrity rule; NMEA 2000 reads only whether the heading may go out
    rule = IntegrityRule(math.radians(cfg.navigation.degraded_sigma_deg), cfg.aiding.lost_after_s)

    def judge(snapshot: Snapshot) -> Integrity:
        assert snapshot.state is not None
        return rule.judge(snapshot.state, snapshot.heading_rad, snapshot.sigma_rad)

    def on_step(t_s: float, snapshot: Snapshot) -> None:
        # publisher clock = data time at the end of the last sample fed (its time + one
        # sample period): N samples from t0 have been seen at t0 + N / rate_hz
        assert publishing and snapshot.state is not None  # called only when publishing, after a read
        now = t_s + dt
        if alerts is not None:
            alerts.replay_tick(cfg, pipe, snapshot, judge(snapshot), now)
        for output in files.values():
            output.update(snapshot.published(), judge(snapshot))
            output.poll(now)
        if pub is None or now < pub.idle_until_s():  # nothing can be sent yet (no bus): skip the poll
            return
        t_ref[0] = now
        pub.update(snapshot.published(), judge(snapshot))
        pub.poll(now)

    def wanted(t_s: float) -> bool:  # a step on_step does something with
        return bool(files) or pub is None or t_s + dt >= pub.idle_until_s()

    def after_chunk() -> None:
        if publishing and pipe.last_t_s is not None:
            on_step(pipe.last_t_s, pipe.snapshot)
        if keeper is not None:
            keeper.maybe_save(pipe)

    counts = skipped if skipped is not None else {}
    counts.setdefault("too_long", 0)
    counts.setdefault("malformed", 0)
    try:
        if pipe.driver.kind == "can":
            _replay_can(pipe, _candump_messages(log_path, counts), publishing, after_chunk, aid)
        else:
            _replay_stream(pipe, log_path, chunk, on_step if publishing else None, aid, wanted, keeper)
        if aid is not None:
            aid.deliver_rest()
        if keeper is not None:
            keeper.save_at_stop(pipe)
    finally:
        for output in files.values():
            output.close()
        if pub is not None:
            pub.close()
    return pipe, pub


def _candump_messages(log_path: str, counts: dict[str, int]) -> Iterator[can.Message]:
    """The frames of a candump -L log, in order; over-long and malformed lines are
    counted in ``counts`` (``too_long``, ``malformed``) and skipped."""
    from ..output.candump import CandumpReader

    reader = CandumpReader(log_path)
    try:
        yield from reader
    finally:
        counts["too_long"] += reader.too_long
        counts["malformed"] += reader.malformed


def _replay_can(
    pipe: Pipeline,
    messages: Iterable[can.Message],
    publishing: bool,
    after_chunk: Callable[[], None],
    aid: ReplayedAiding | None = None,
) -> None:
    """Feed CAN frames in batches: REPLAY_STEP_S of log time while publishing (the
    publisher clock must advance at the live poll rate), larger ones otherwise. Aiding
    entries go on after the batch that passes their time."""
    batch: list[can.Message] = []
    t_first = 0.0
    for msg in messages:
        if batch and (
            len(batch) >= REPLAY_CAN_BATCH or (publishing and msg.timestamp - t_first >= REPLAY_STEP_S - 1e-6)
        ):  # candump: us
            pipe.feed_can(batch)
            batch = []
            if aid is not None:
                aid.deliver_due()
            after_chunk()
        if not batch:
            t_first = msg.timestamp
        batch.append(msg)
    if batch:
        pipe.feed_can(batch)
        if aid is not None:
            aid.deliver_due()
        after_chunk()


def _replay_stream(
    pipe: Pipeline,
    log_path: str,
    chunk: int,
    on_step: Callable[[float, Snapshot], None] | None,
    aid: ReplayedAiding | None = None,
    wanted: Callable[[float], bool] | None = None,
    keeper: StateKeeper | None = None,
) -> None:
    """Feed a raw byte log ``chunk`` bytes at a time; with ``on_step`` (publishing) in
    steps of REPLAY_STEP_S of data, each followed by ``on_step`` (those ``wanted`` takes). With ``aid`` the
    blocks are cut after the sample each aiding entry arrived at, and the entry is
    handed on there (as live: between two reads)."""
    from ..safe_io import open_regular

    step = max(1, int(round(pipe.rate_hz * REPLAY_STEP_S)))
    with open_regular(log_path) as f:
        while data := f.read(chunk):
            block = pipe.driver.feed(data)
            while len(block):
                k = len(block) if aid is None else aid.split_at(block.t_s)
                if k == 0:  # an entry between the last sample processed and this block
                    assert aid is not None
                    aid.deliver_next()
                    continue
                piece, block = (
                    (block, block.select(slice(0, 0)))
                    if k == len(block)
                    else (block.select(slice(0, k)), block.select(slice(k, None)))
                )
                if on_step is None:
                    pipe.process(piece)
                else:
                    pipe.process_stepped(piece, step, on_step, wanted)
                if keeper is not None:
                    keeper.maybe_save(pipe)
                if aid is not None:
                    aid.deliver_due()

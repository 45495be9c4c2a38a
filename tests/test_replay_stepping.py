"""``replay`` takes shortcuts for speed (whole chunks through the pipeline, publisher polls
skipped while nothing can be due); its NMEA 2000 output must be byte for byte what the
plain data-clock loop gives: ``process`` one 50 ms step, hand the state to the publisher,
poll at the data time, repeat. The capture has everything that changes what is published:
first alignment, refinements, a periodic realignment, a turn (motion, then a new
alignment) and chunk boundaries in the middle of frames and windows."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gyroservice.config import load_config
from gyroservice.daemon.commands import REPLAY_STEP_S, replay
from gyroservice.drivers import make_driver
from gyroservice.earth import Site
from gyroservice.engine.options import EngineOptions
from gyroservice.engine.pipeline import Pipeline
from gyroservice.integrity import IntegrityRule
from gyroservice.output.publisher import Nmea2000Publisher
from gyroservice.samples import ImuBlock
from gyroservice.sim import ImuErrors, Pose, simulate_static
from gyroservice.state import BaseMotion
from tests.helpers.harness import write_config

RATE = 200.0
T_END = 75.0
T_TURN, TURN_S, TURN_DPS = 40.0, 2.0, 3.0
FRAME = 36  # bytes per frame: KVH 1750 Format A, the kvh1750 driver default


def _capture(path, cfg, turn_dps=TURN_DPS):
    site = Site.from_deg(45.0, 7.0, 100.0)
    err = ImuErrors.from_profile(cfg.sensor_profile, None)
    blocks = list(simulate_static(Pose(site, 0.01, -0.02, math.radians(30.0)), err, RATE, T_END, seed=4))
    b = ImuBlock.concat(blocks)
    g = b.gyro_rad_s.copy()
    i0, i1 = int(T_TURN * RATE), int((T_TURN + TURN_S) * RATE)
    g[i0:i1, 2] += math.radians(turn_dps)  # a turn: the monitor sees the rate; gravity unchanged
    g += 2e-6 * np.sin(np.arange(len(b))[:, None] / 7.0)  # a wandering rate for 127251 to show
    path.write_bytes(make_driver("kvh1750", RATE, {}).encode(ImuBlock.from_arrays(b.t_s, g, b.accel_mps2)))


def _config(
    d, method: str, duration_s: float, extra: str, edits: dict[str, str] | None = None, sensor="lownoise.toml"
):
    """The config of these replays: a KVH 1750 capture file ``d/cap.bin`` at ``RATE``, the
    sensor profile ``sensor`` (default the low-noise one), ``method`` over windows of
    ``duration_s``; ``edits`` replace text in it."""
    cfg_path = write_config(
        d,
        driver="kvh1750",
        url=str(d / "cap.bin"),
        transport="file",
        rate_hz=RATE,
        channel="can0",
        duration_s=duration_s,
        sensor=sensor,
        level="WARNING",
        extra=extra,
    )
    text = cfg_path.read_text().replace('method = "differential"', f'method = "{method}"')
    for old, new in (edits or {}).items():
        text = text.replace(old, new)
    cfg_path.write_text(text)
    return load_config(cfg_path)


def _reference(cfg, capture, out):
    """The plain loop replay shortcuts: one process() per step, publish, poll."""
    pipe = Pipeline(
        EngineOptions.from_config(cfg), driver=make_driver(cfg.input.driver, RATE, cfg.input.driver_options)
    )
    clock = [0.0]
    n = cfg.output.nmea2000
    pub = Nmea2000Publisher(
        n.channel,
        None,
        n.bitrate,
        source_address=n.source_address,
        priorities=n.priorities.model_dump(),
        log=out,
        wall_clock=lambda: clock[0],
    )
    block = pipe.driver.feed(capture.read_bytes())
    step = int(round(RATE * REPLAY_STEP_S))
    rule = IntegrityRule(math.radians(cfg.navigation.degraded_sigma_deg), cfg.aiding.lost_after_s)
    for k in range(0, len(block), step):
        pipe.process(block.select(slice(k, k + step)))
        clock[0] = now = pipe.last_t_s + 1.0 / RATE
        snap = pipe.snapshot
        pub.update(snap.published(), rule.judge(snap.state, snap.heading_rad, snap.sigma_rad))
        pub.poll(now)
    pub.close()
    return pipe


CASES = [  # (method, turn rate deg/s over 2 s, chunk bytes)
    ("differential", TURN_DPS, FRAME * 1000 + 7),
    ("differential", TURN_DPS, FRAME * 4001 + 35),
    ("differential", TURN_DPS, 1 << 20),
    ("two-position", 45.0, FRAME * 1000 + 7),  # a 90 deg turn: the method's two positions
    # auto: through motion; between refinements its still windows go in runs (Pipeline._quiet)
    ("auto", TURN_DPS, 1 << 20),
]


@pytest.mark.parametrize("method,turn_dps,chunk", CASES)
def test_replay_output_equals_the_step_by_step_loop(low_noise_dir, method, turn_dps, chunk):
    d = low_noise_dir
    cfg = _config(d, method, 8.0, NAV_OFF, {"tf_s = 0.05": "tf_s = 0.05\nrealign_interval_s = 25.0"})
    _capture(d / "cap.bin", cfg, turn_dps)

    ref = _reference(cfg, d / "cap.bin", d / "ref.log")
    pipe, _pub = replay(cfg, str(d / "cap.bin"), out=str(d / "out.log"), chunk=chunk)

    # the scenario did what it is for: aligned before the turn (single-position methods,
    # twice: again after it) or after it (two-position), motion seen
    assert ref.motion_events >= 1 and ref.state == "ALIGNED"
    assert ref.alignments == (2 if method != "two-position" else 1)
    got, want = (d / "out.log").read_text(), (d / "ref.log").read_text()
    assert len(want.splitlines()) > 1500
    assert got == want
    assert all(line.split()[1] == "can0" for line in got.splitlines())  # the configured channel, no bus
    assert (pipe.samples_in, pipe.state, pipe.motion_events, pipe.alignments) == (
        ref.samples_in,
        ref.state,
        ref.motion_events,
        ref.alignments,
    )
    assert pipe.solution.heading_deg == pytest.approx(ref.solution.heading_deg, abs=1e-9)


SWAY_CASES = [FRAME * 1000 + 7, FRAME * 4001 + 35, 1 << 20]
# The stationarity gate loosened so that the quay sway passes as "still" (the monitor has
# no SWAYING verdict yet: until it does, a swaying window is MOVING and `sway` restarts)
LOOSE_GATE = "\n[stationarity]\nmax_rate_dps = 20.0\nmax_vibration_mg = 300.0\n"
#: the cases above and below the moving one: the north finder alone: navigation off
#: (tests/test_engine_navigation.py has it on); a turn there is motion and a new alignment,
#: and the sway method's attitude is followed between solves
NAV_OFF = "\n[navigation]\nenabled = false\n"


@pytest.mark.parametrize("chunk", SWAY_CASES)
def test_replay_of_a_swaying_capture_equals_the_step_by_step_loop(low_noise_dir, chunk):
    """Method ``sway`` declares its solution the attitude at its latest sample: between
    solves the published attitude follows the gyro (gyroservice.engine.follow). Replay must
    still give the plain loop's bytes, through a periodic realignment and a turn."""
    from gyroservice.sim.trajectory import Trajectory, named_motion, simulate_trajectory

    d = low_noise_dir
    cfg = _config(d, "sway", 30.0, LOOSE_GATE + NAV_OFF, {"tf_s = 0.05": "realign_interval_s = 45.0"})
    site = Site.from_deg(45.0, 7.0, 100.0)
    traj = Trajectory(site, 0.01, -0.02, math.radians(30.0), named_motion("quay"))
    err = ImuErrors.from_profile(cfg.sensor_profile, None)
    b = ImuBlock.concat(list(simulate_trajectory(traj, err, RATE, T_END, seed=4)))
    g = b.gyro_rad_s.copy()
    i0 = int(68.0 * RATE)
    g[i0 : i0 + int(TURN_S * RATE), 2] += math.radians(45.0)  # a turn late in the run: motion
    (d / "cap.bin").write_bytes(
        make_driver("kvh1750", RATE, {}).encode(ImuBlock.from_arrays(b.t_s, g, b.accel_mps2))
    )

    ref = _reference(cfg, d / "cap.bin", d / "ref.log")
    pipe, _pub = replay(cfg, str(d / "cap.bin"), out=str(d / "out.log"), chunk=chunk)
    assert ref.motion_events >= 1 and ref.alignments == 1
    got, want = (d / "out.log").read_text(), (d / "ref.log").read_text()
    assert len(want.splitlines()) > 1000
    assert got == want
    assert (pipe.samples_in, pipe.state, pipe.motion_events) == (ref.samples_in, ref.state, ref.motion_events)


def test_the_published_attitude_follows_the_sway_between_solves(low_noise_dir):
    """Fed in 50 ms steps, the pipeline publishes after every step the attitude at its
    last sample. Between two solves its error against the trajectory (a rotation vector
    in NED) keeps the solution's error: it may only drift by the gyro's white noise over
    the <= 10 s since the solve, 3 ARW sqrt(10 s) (noise-only data, no bias), while the
    roll swings by degrees (a held attitude would be off by up to the 3 deg sway)."""
    from gyroservice.attitude import attitude_error_ned, dcm_bn_from_euler
    from gyroservice.sim.trajectory import Trajectory, named_motion, simulate_trajectory

    d = low_noise_dir
    cfg = _config(d, "sway", 30.0, LOOSE_GATE + NAV_OFF)
    traj = Trajectory(Site.from_deg(45.0, 7.0, 100.0), 0.01, -0.02, math.radians(30.0), named_motion("quay"))
    pipe = Pipeline(EngineOptions.from_config(cfg))
    step = int(RATE * REPLAY_STEP_S)
    drift_bound_rad = 3 * cfg.sensor_profile.gyro_arw_rad_sqrt_s * math.sqrt(10.0)
    rolls, drifts, solves, at_solve = [], [], set(), None
    for blk in simulate_trajectory(
        traj, ImuErrors.from_profile(cfg.sensor_profile, None), RATE, 60.0, seed=4
    ):
        for k in range(0, len(blk), step):
            piece = blk.select(slice(k, k + step))
            pipe.process(piece)
            if pipe.state != "ALIGNED":
                continue
            p = pipe.snapshot
            err = attitude_error_ned(
                dcm_bn_from_euler(p.roll_rad, p.pitch_rad, p.yaw_rad), traj.C_bn(float(piece.t_s[-1]))
            )
            if id(pipe.solution) not in solves:  # a new solve: its error is the reference
                solves.add(id(pipe.solution))
                at_solve = err
            drifts.append(np.linalg.norm(err - at_solve))
            rolls.append(p.roll_rad)
    assert len(solves) == 4 and len(drifts) > 500
    assert max(drifts) < drift_bound_rad
    assert np.ptp(rolls) > math.radians(4.0)  # the roll of the 3 deg sway, not one value per solve


def test_method_sway_aligns_through_the_classifiers_first_horizon(low_noise_dir):
    """With the real classifier (no loosened gate) the first 60 s of a swaying base are
    provisional MOVING: method ``sway`` takes them (it works on a swaying base) instead of
    restarting on each, so it aligns after its duration_s of data, not after the horizon
    plus duration_s; its heading is right (3 x its sigma)."""
    from gyroservice.attitude import attitude_error_ned, dcm_bn_from_euler
    from gyroservice.sim.trajectory import Trajectory, named_motion, simulate_trajectory

    d = low_noise_dir
    cfg = _config(d, "sway", 30.0, NAV_OFF)
    heading_rad = math.radians(30.0)
    traj = Trajectory(Site.from_deg(45.0, 7.0, 100.0), 0.01, -0.02, heading_rad, named_motion("quay"))
    pipe = Pipeline(EngineOptions.from_config(cfg))
    first_s = None
    for blk in simulate_trajectory(
        traj, ImuErrors.from_profile(cfg.sensor_profile, None), RATE, 55.0, seed=5
    ):
        pipe.process(blk)
        if first_s is None and pipe.state == "ALIGNED":
            first_s = float(blk.t_s[-1])
    assert pipe.base_motion is BaseMotion.MOVING and pipe.motion_events == 0  # provisional all along
    assert first_s is not None and first_s <= 32.0, first_s
    p = pipe.snapshot  # the attitude at the last sample, against the trajectory's there
    err = attitude_error_ned(
        dcm_bn_from_euler(p.roll_rad, p.pitch_rad, p.yaw_rad), traj.C_bn(float(blk.t_s[-1]))
    )
    assert abs(err[2]) < 3 * math.radians(pipe.solution.heading_sigma_deg)


NAV_CASES = [FRAME * 1000 + 7, FRAME * 4001 + 35, 1 << 20]


@pytest.mark.parametrize("chunk", NAV_CASES)
def test_replay_of_a_moving_capture_equals_the_step_by_step_loop(short_dir, chunk):
    """Navigation mode (the default): aligned on the still start, then under way with
    turns (PyPI python-ins truth, tests/helpers/voyage.py). The navigator takes whole windows,
    the follower carries its attitude to every step's end, the rate of turn is the change
    of heading over the step: replay gives the plain loop's bytes."""
    from gyroservice.config.profiles import save_sensor_profile
    from tests.helpers.voyage import draw_errors, fog_class_profile, noisy_blocks, ship_truth

    d = short_dir
    save_sensor_profile(fog_class_profile(RATE), d / "fogclass.toml")
    cfg = _config(d, "differential", 20.0, "", sensor="fogclass.toml")
    tr = ship_truth(
        RATE,
        90.0,
        start_s=25.0,
        speed_up_s=10.0,
        turns=((60.0, 40.0), (-45.0, 70.0)),
        turn_rate_dps=8.0,
        roll_deg=0.0,
        pitch_deg=0.0,
    )
    b = ImuBlock.concat(list(noisy_blocks(tr, draw_errors(cfg.sensor_profile, np.random.default_rng(2)), 2)))
    (d / "cap.bin").write_bytes(make_driver("kvh1750", RATE, {}).encode(b))

    ref = _reference(cfg, d / "cap.bin", d / "ref.log")
    pipe, _pub = replay(cfg, str(d / "cap.bin"), out=str(d / "out.log"), chunk=chunk)
    assert ref.nav is not None and ref.alignments == 1 and ref.motion_events >= 1
    assert ref.state == "NAVIGATING"
    got, want = (d / "out.log").read_text(), (d / "ref.log").read_text()
    assert len(want.splitlines()) > 1500
    assert got == want
    assert (pipe.samples_in, pipe.state, pipe.motion_events) == (ref.samples_in, ref.state, ref.motion_events)
    assert pipe.nav.snapshot.heading_rad == ref.nav.snapshot.heading_rad


@pytest.mark.parametrize("chunk", [FRAME * 1000 + 7, FRAME * 4001 + 35, 1 << 20])
def test_replay_of_still_passes_equals_the_step_by_step_loop(low_noise_dir, chunk, monkeypatch):
    """Navigation on a still base: still windows go to the navigator in passes of
    STILL_PASS_WINDOWS (counted in windows, not in reads), the turn at 40 s flushes a
    partial pass at once. Replay gives the plain loop's bytes; the passes did happen."""
    from gyroservice.nav import navigator

    passes = []
    still = navigator.Navigator.update_still
    monkeypatch.setattr(
        navigator.Navigator,
        "update_still",
        lambda self, block: passes.append(len(block)) or still(self, block),
    )
    d = low_noise_dir
    cfg = _config(d, "differential", 8.0, "")
    _capture(d / "cap.bin", cfg)

    ref = _reference(cfg, d / "cap.bin", d / "ref.log")
    pipe, _pub = replay(cfg, str(d / "cap.bin"), out=str(d / "out.log"), chunk=chunk)
    assert (
        ref.nav is not None and ref.motion_events >= 1
    )  # (a gyro-only turn leaves a drift: NAVIGATING after)
    got, want = (d / "out.log").read_text(), (d / "ref.log").read_text()
    assert len(want.splitlines()) > 1500
    assert got == want
    assert pipe.nav.snapshot.heading_rad == ref.nav.snapshot.heading_rad
    assert max(passes) > RATE and ref.navigation_status()["measurements"]["zupt"]["used"] >= 20

"""The engine's navigation mode (gyroservice.engine.navigation) through the pipeline, on a
ship's run made by PyPI ``python-ins`` (tests/helpers/voyage.py): still at the quay for the
alignment, then under way at 5 m/s with turns. After the first heading it is never
withdrawn, stays within the reported sigma of the truth through the turns, and the rate of
turn follows the heading's; on a still base it stays at the gyro's noise across the
navigator's restart at a refinement, and comes with the first heading."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gyroservice.config import load_config
from gyroservice.config.profiles import save_sensor_profile
from gyroservice.engine.options import EngineOptions
from gyroservice.engine.pipeline import Pipeline
from gyroservice.state import DaemonState
from tests.helpers.harness import write_config
from tests.helpers.voyage import draw_errors, fog_class_profile, noisy_blocks, ship_truth

RATE_HZ = 200.0
DURATION_S = 300.0
ALIGN_S = 30.0
TURNS = ((90.0, 90.0), (-120.0, 150.0), (45.0, 230.0))  # (deg, start s) at 6 deg/s peak
STEP = 10  # samples per process() call (50 ms)


def truth():
    return ship_truth(
        RATE_HZ,
        DURATION_S,
        start_s=50.0,
        speed_up_s=30.0,
        turns=TURNS,
        turn_rate_dps=6.0,
        roll_deg=0.0,
        pitch_deg=0.0,
    )


def nav_config(d, extra: str = ""):
    """A daemon config at the truth's site (lat 45, lon 10, height 0) with the FOG-class profile."""
    save_sensor_profile(fog_class_profile(RATE_HZ), d / "fogclass.toml")
    path = write_config(
        d,
        driver="kvh1750",
        url=str(d / "cap.bin"),
        transport="file",
        rate_hz=RATE_HZ,
        channel="can0",
        duration_s=ALIGN_S,
        sensor="fogclass.toml",
        level="WARNING",
        extra=extra,
    )
    text = (
        path.read_text()
        .replace("longitude_deg = 7.0", "longitude_deg = 10.0")
        .replace("height_m = 100.0", "height_m = 0.0")
    )
    path.write_text(text)
    return load_config(path)


def wrap_deg(x):
    return (np.asarray(x) + 180.0) % 360.0 - 180.0


def run(cfg, tr, seed=3):
    """Feed the run in 50 ms steps; per step: (count, state, heading rad|None, sigma, rate)."""
    err = draw_errors(cfg.sensor_profile, np.random.default_rng(seed))
    pipe = Pipeline(EngineOptions.from_config(cfg))
    out = []
    for b in noisy_blocks(tr, err, seed, block_s=STEP / RATE_HZ):
        pipe.process(b)
        p = pipe.snapshot
        on = pipe.state.publishes_heading
        out.append(
            (
                pipe.samples_in,
                pipe.state,
                p.heading_rad if on else None,
                p.sigma_rad,
                p.rate_rad_s if on else None,
            )
        )
    return pipe, out


@pytest.fixture(scope="module")
def moving_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("nav")
    tr = truth()
    pipe, out = run(nav_config(d), tr)
    return tr, pipe, out


def test_the_heading_is_never_withdrawn_after_the_first(moving_run):
    _tr, pipe, out = moving_run
    first = next(i for i, r in enumerate(out) if r[2] is not None)
    assert out[first][0] <= (ALIGN_S + 2.0) * RATE_HZ  # aligned on the still part
    after = out[first:]
    assert all(r[2] is not None and r[1].publishes_heading for r in after)
    states = {r[1] for r in after}
    assert DaemonState.NAVIGATING in states and DaemonState.ALIGNED in states, states
    assert DaemonState.MOTION not in states
    assert pipe.alignments == 1 and pipe.realign.realignments == 0  # moving never restarts it


def test_heading_stays_within_the_reported_sigma_through_the_turns(moving_run):
    """The error (published heading minus the truth at the same sample) within 3 sigma of
    the published sigma at every step, turns included; the sigma itself honest-sized
    (it is the FOG-class alignment's, not inflated)."""
    tr, _pipe, out = moving_run
    rows = [r for r in out if r[2] is not None]
    k = np.array([r[0] for r in rows])
    err = wrap_deg(np.degrees([r[2] for r in rows]) - np.degrees(tr.rph_rad[k, 2]))
    sig = np.degrees([r[3] for r in rows])
    assert np.all(np.abs(err) <= 3.0 * sig), (np.abs(err) / sig).max()
    assert sig.max() < 0.5  # FOG class: never degraded on this run
    in_turns = np.abs(tr.heading_rate_rad_s[k]) > math.radians(1.0)
    assert in_turns.sum() > 50 * RATE_HZ / STEP  # the turns were seen


def test_rate_of_turn_is_the_rate_of_change_of_heading(moving_run):
    """127251: the rate over each step against the truth's mean rate of change of heading
    over it (level hull: the two are the same); R-NAV's median error <= 0.02 deg/s."""
    tr, _pipe, out = moving_run
    rows = [(r[0], r[4]) for r in out if r[4] is not None]
    k = np.array([c for c, _ in rows])
    true_rate = (
        np.degrees(wrap_deg(np.degrees(tr.rph_rad[k, 2] - tr.rph_rad[k - STEP, 2])) * math.pi / 180.0)
        * RATE_HZ
        / STEP
    )
    got = np.degrees([r for _, r in rows])
    e = np.abs(got - true_rate)
    in_turns = np.abs(true_rate) > 1.0
    assert np.median(e) <= 0.02 and np.median(e[in_turns]) <= 0.02, (np.median(e), np.median(e[in_turns]))


@pytest.mark.parametrize("stepped", [False, True], ids=["process", "process_stepped"])
def test_rate_of_turn_on_a_still_base_is_continuous_across_a_refinement(tmp_path, stepped):
    """A still, tilted base with navigation on: the standing refinement restarts the
    navigator (and the follower from it) about 40 s after the first heading; the rate of
    turn is the gyro's rate about the vertical, so that restart does not show in it (it
    was the difference of two headings: a one-step spike of degrees per second), and the
    first published step carries one. Both the live path (``process`` per read) and
    replay's (``process_stepped``)."""
    from gyroservice.earth import Site
    from gyroservice.sim import ImuErrors, Pose, simulate_static

    cfg = nav_config(tmp_path)
    pipe = Pipeline(EngineOptions.from_config(cfg))
    pose = Pose(Site.from_deg(45.0, 10.0, 0.0), math.radians(1.0), math.radians(-2.0), math.radians(33.0))
    errors = ImuErrors.from_profile(cfg.sensor_profile, np.random.default_rng(5))
    published = []  # (sample count, rate rad/s or None) of every step with a heading out

    def on_step(t_s, snap):
        out = snap.published()
        if out.heading_rad is not None:
            published.append((round(t_s * RATE_HZ), out.rate_rad_s))

    for b in simulate_static(
        pose, errors, RATE_HZ, 110.0, seed=2, block_s=(4 if stepped else 1) * STEP / RATE_HZ
    ):
        if stepped:
            pipe.process_stepped(b, STEP, on_step)
        else:
            pipe.process(b)
            on_step(float(b.t_s[-1]), pipe.snapshot)
    assert pipe.realign.refinements >= 1  # the navigator did restart from a refined solution
    assert published and published[0][0] <= (ALIGN_S + 2.0) * RATE_HZ
    assert all(r is not None for _, r in published), [c for c, r in published if r is None][:5]
    rates_dps = np.degrees([r for _, r in published])
    assert np.abs(rates_dps).max() < 0.05, (
        np.abs(rates_dps).max(),
        published[int(np.abs(rates_dps).argmax())][0],
    )


def test_status_counts_the_measurements(moving_run):
    _tr, pipe, _out = moving_run
    st = pipe.navigation_status()
    assert st["active"] and st["realignments"] == 0
    z = st["measurements"]["zupt"]
    assert z["used"] >= ALIGN_S // 2 and z["received"] == z["used"] + z["rejected"]
    assert st["speed_mps"] == pytest.approx(5.0, abs=0.5)  # free inertial, 4 min under way


def test_above_the_sigma_limit_it_is_degraded_but_keeps_publishing(tmp_path):
    """degraded_sigma_deg below the alignment's sigma: DEGRADED from the first heading on,
    the heading still flows."""
    tr = truth()
    cfg = nav_config(tmp_path, extra="\n[navigation]\ndegraded_sigma_deg = 0.01\n")
    pipe, out = run(cfg, tr)
    first = next(i for i, r in enumerate(out) if r[2] is not None)
    after = out[first:]
    assert all(r[2] is not None for r in after)
    assert {r[1] for r in after} == {DaemonState.DEGRADED}
    # the alignment itself is above the limit: a new one cannot do better, none is asked
    # for until the sigma has grown (REALIGN_GROWTH) - not in 4 min of FOG-class navigation
    assert pipe.navigation_status()["realigning"] is None and pipe.realign.realignments == 0
    assert "heading sigma" in pipe.state_reason


def test_a_periodic_realignment_replaces_the_state_without_a_gap(tmp_path):
    """realign_interval_s on a still base: the aligner collects again while the navigator
    publishes; its solution replaces the navigator's, the heading never drops."""
    from gyroservice.earth import Site
    from gyroservice.sim import ImuErrors, Pose, simulate_static

    cfg = nav_config(tmp_path, extra="")
    text = cfg.source_path.read_text().replace("tf_s = 0.05", "tf_s = 0.05\nrealign_interval_s = 20.0")
    cfg.source_path.write_text(text)
    cfg = load_config(cfg.source_path)
    pipe = Pipeline(EngineOptions.from_config(cfg))
    pose = Pose(Site.from_deg(45.0, 10.0, 0.0), 0.01, -0.02, math.radians(30.0))
    seen = []
    for b in simulate_static(
        pose,
        ImuErrors.from_profile(cfg.sensor_profile, np.random.default_rng(1)),
        RATE_HZ,
        120.0,
        seed=3,
        block_s=STEP / RATE_HZ,
    ):
        pipe.process(b)
        seen.append(pipe.snapshot.heading_rad if pipe.state.publishes_heading else None)
    first = next(i for i, h in enumerate(seen) if h is not None)
    assert all(h is not None for h in seen[first:])
    assert (
        pipe.realign.realignments == 1 and pipe.alignments == 1
    )  # asked at 50 s, solved at 80 s, adopted at 110 s (REFINE_HOLD_S)
    assert pipe.state == DaemonState.ALIGNED


def test_a_stop_after_the_turns_refines_the_heading_without_a_gap(tmp_path):
    """Stopping again (ZUPT in the navigator): the heading keeps flowing and its sigma
    shrinks below what it was under way (FOG class: it grew little in 70 s under way, and
    the stop takes part of it back; tests/test_nav_measurements.py has the long case)."""
    tr = ship_truth(
        RATE_HZ,
        260.0,
        start_s=50.0,
        speed_up_s=20.0,
        turns=((90.0, 80.0),),
        turn_rate_dps=6.0,
        roll_deg=0.0,
        pitch_deg=0.0,
        stop_s=120.0,
    )
    pipe, out = run(nav_config(tmp_path), tr)
    first = next(i for i, r in enumerate(out) if r[2] is not None)
    assert all(r[2] is not None for r in out[first:])
    k = np.array([r[0] for r in out])
    sig = np.array([np.nan if r[3] is None else r[3] for r in out])
    under_way = sig[(k > 110 * RATE_HZ) & (k < 120 * RATE_HZ)].max()
    stopped = sig[-1]
    assert stopped < under_way, (np.degrees(stopped), np.degrees(under_way))
    assert out[-1][1] == DaemonState.ALIGNED
    # ZUPTs: ~20 on the still part before leaving, ~120 after the stop (at 140 s)
    assert pipe.navigation_status()["measurements"]["zupt"]["used"] >= 100


@pytest.mark.parametrize("limit_deg, state, mode", [(0.5, "NAVIGATING", "A"), (0.01, "DEGRADED", "E")])
def test_status_sd_notify_and_ths_while_under_way(tmp_path, limit_deg, state, mode):
    """The service's view in a turn (near its 6 deg/s peak): status JSON (strict JSON: no NaN), the
    sd_notify STATUS line and the THS mode (E only in DEGRADED)."""
    import json

    from gyroservice.daemon.service import GyroService

    tr = ship_truth(
        RATE_HZ,
        92.0,
        start_s=40.0,
        speed_up_s=20.0,
        turns=((90.0, 75.0),),
        turn_rate_dps=6.0,
        roll_deg=0.0,
        pitch_deg=0.0,
    )
    cfg = nav_config(tmp_path, extra=f"\n[navigation]\ndegraded_sigma_deg = {limit_deg}\n")
    svc = GyroService(cfg, status_socket=False, install_signals=False)
    err = draw_errors(cfg.sensor_profile, np.random.default_rng(3))
    for b in noisy_blocks(tr, err, 3, block_s=0.5):
        svc.pipeline.process(b)
        svc.deliver()
    st = svc.status_dict()
    json.dumps(st, allow_nan=False)
    assert st["state"] == state and st["ths_mode"] == mode
    k = svc.pipeline.samples_in
    assert abs(wrap_deg(st["heading_deg"] - np.degrees(tr.rph_rad[k, 2]))) < 3 * st["heading_sigma_deg"]
    n = int(0.5 * RATE_HZ)  # the last read's rate of turn: its change of heading
    true_dps = wrap_deg(np.degrees(tr.rph_rad[k, 2] - tr.rph_rad[k - n, 2])) * RATE_HZ / n
    assert true_dps > 5.0 and st["rate_of_turn_dps"] == pytest.approx(true_dps, abs=0.01)
    assert st["navigation"]["active"] and st["navigation"]["measurements"]["zupt"]["used"] > 0
    assert svc.status_line().startswith(f"{state.lower()}: heading ")

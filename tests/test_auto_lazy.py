"""Method ``auto`` on a still base does what its still method does and little more: the parts
it also feeds (two-position, sway) take the still windows in runs, the still part gets the
caller's blocks whole, and nothing is solved twice or before it can be used. Counted with spies,
not timed (benchmarks/align_perf.py measures the time)."""

import numpy as np
import pytest

from gyroservice.aligners import auto as auto_mod
from gyroservice.aligners import two_position as tp
from gyroservice.aligners.base import WindowContext, make_aligner
from gyroservice.config.profiles import load_sensor_profile
from gyroservice.earth import Site
from gyroservice.errors import AlignmentError
from gyroservice.samples import ImuBlock
from gyroservice.sim import ImuErrors, Pose, simulate_static
from gyroservice.sim.two_position import simulate_two_position
from gyroservice.state import BaseMotion

RATE = 100.0
FOG = load_sensor_profile("fog100")
SITE = Site.from_deg(50.0, 7.0, 0.0)


def still_blocks(seed, duration_s, block_s):
    pose = Pose(SITE, 0.01, -0.02, np.radians(33.0))
    return list(
        simulate_static(
            pose,
            ImuErrors.from_profile(FOG, np.random.default_rng(seed)),
            RATE,
            duration_s,
            seed=seed,
            block_s=block_s,
        )
    )


def spy(obj, name, calls):
    real = getattr(obj, name)

    def wrapped(*args, **kwargs):
        calls.append(args)
        return real(*args, **kwargs)

    setattr(obj, name, wrapped)


def test_offline_on_a_still_base_the_still_part_gets_the_callers_blocks_and_two_position_runs():
    blocks = still_blocks(1, 300.0, 25.0)
    auto = make_aligner("auto", SITE, FOG)
    still_calls, two_windows, two_runs, pos_adds = [], [], [], []
    spy(auto.still, "update", still_calls)
    spy(auto.two, "_window", two_windows)
    spy(auto.two, "update_still_windows", two_runs)
    spy(auto.two._pos_acc, "add", pos_adds)
    for b in blocks:
        auto.update(b)
    sol = auto.solution()
    assert sol.method_used == "differential"
    # whole blocks, in order, each once (what differential alone gets from the same caller)
    assert [len(a[0]) for a in still_calls] == [len(b) for b in blocks]
    assert all(a[0] is b for a, b in zip(still_calls, blocks, strict=False))
    # two-position: no window one by one; its position's means in batches, not per window
    assert two_windows == []
    assert sum(a[1] for a in two_runs) == 300 and len(two_runs) <= 300 * RATE / auto_mod.STILL_BATCH_N + len(
        blocks
    )
    assert len(pos_adds) <= int(np.ceil(300 * RATE / tp.POS_BATCH_N)) + 1
    assert auto.two.windows == 300 and auto.two.moving_windows == 0 and auto.two.turns_seen == 0
    assert auto.sway.samples == 0


def test_bound_auto_solves_nothing_before_its_duration_and_once_per_state_of_the_data():
    auto = make_aligner("auto", SITE, FOG)
    auto.bind(WindowContext(RATE, 1.0, 60.0, 0.1, 1.0))
    block = ImuBlock.concat(still_blocks(2, 90.0, 10.0))
    solves, runs = [], []
    spy(auto.still, "solution", solves)
    spy(auto.two, "update_still_windows", runs)
    n = int(RATE)
    for k in range(59):
        auto.update_window(block.select(slice(k * n, (k + 1) * n)), BaseMotion.STILL)
        with pytest.raises(AlignmentError, match="of 60 s"):
            auto.solution()
    # "not yet" told from the still data's length: nothing solved, nothing handed over yet
    assert solves == [] and runs == []
    for k in range(59, 61):
        auto.update_window(block.select(slice(k * n, (k + 1) * n)), BaseMotion.STILL)
    first = auto.solution()
    assert auto.solution() is first and len(solves) == 1  # the pipeline asks twice: solved once
    auto.update_window(block.select(slice(61 * n, 62 * n)), BaseMotion.STILL)
    assert auto.solution().duration_s > first.duration_s and len(solves) == 2


def windows_of(blocks):
    block = ImuBlock.concat(list(blocks))
    n = int(RATE)
    return [block.select(slice(k, k + n)) for k in range(0, len(block) - n + 1, n)]


@pytest.mark.parametrize(
    "profile, still_dps, first_s, turn_deg, turn_s",
    [
        (FOG, 5.0, 60.37, 120.0, 20.0),  # the turn's first window, 63 % in it, called STILL
        (
            None,
            1.0,
            60.37,
            21.0,
            240.0,
        ),  # a turn at 0.09 deg/s, all called STILL: the sensitive test (no profile)
        (
            FOG,
            10.0,
            0.01,
            120.0,
            20.0,
        ),  # turning from the start, called STILL: the rate test (no reference yet)
    ],
)
def test_two_position_in_runs_segments_as_window_by_window(profile, still_dps, first_s, turn_deg, turn_s):
    """The vectorised path (runs of windows the caller judged STILL) against one by one, on
    a turn between two positions part of which the caller calls STILL (windows with a mean
    rate below ``still_dps``): two-position's own tests must find the same motion in both,
    and the solutions agree to rounding."""
    pose = Pose(SITE, 0.02, -0.03, np.radians(40.0))
    wins = windows_of(
        simulate_two_position(
            pose,
            ImuErrors.from_profile(FOG, np.random.default_rng(7)),
            RATE,
            first_s,
            turn_deg,
            turn_s,
            60.0,
            seed=7,
        )
    )
    verdicts = [
        BaseMotion.MOVING
        if np.degrees(np.linalg.norm(w.gyro_rad_s.mean(axis=0))) > still_dps
        else BaseMotion.STILL
        for w in wins
    ]
    ctx = WindowContext(RATE, 1.0, 60.0, 0.1, 1.0)
    one = make_aligner("two-position", SITE, profile)
    one.bind(ctx)
    for w, v in zip(wins, verdicts, strict=False):
        one.update_window(w, v)
    runs = make_aligner("two-position", SITE, profile)
    runs.bind(ctx)
    pending = []
    for w, v in zip(wins + [None], verdicts + [None], strict=False):
        if v is BaseMotion.STILL and len(pending) < 13:  # runs of up to 13 windows, cut anywhere
            pending.append(w)
            continue
        if pending:
            runs.update_still_windows(ImuBlock.concat(pending), len(pending))
            pending = []
        if v is BaseMotion.STILL:
            pending.append(w)
        elif w is not None:
            runs.update_window(w, v)
    assert one.moving_windows > verdicts.count(BaseMotion.MOVING)
    assert (runs.turns_seen, runs.nudges, runs.windows, runs.moving_windows, runs.samples) == (
        one.turns_seen,
        one.nudges,
        one.windows,
        one.moving_windows,
        one.samples,
    )
    if first_s < 10.0:  # no first position: nothing to solve
        assert one.turns_seen == 0
        return
    assert one.turns_seen == 1
    a, b = one.solution(), runs.solution()
    assert abs(a.heading_deg - b.heading_deg) < 1e-9 and a.heading_sigma_deg == pytest.approx(
        b.heading_sigma_deg, rel=1e-9
    )


def bound_auto():
    auto = make_aligner("auto", SITE, FOG)
    auto.bind(WindowContext(RATE, 1.0, 60.0, 0.1, 1.0))
    return auto


@pytest.mark.parametrize("knock", [False, True])
def test_bound_auto_on_a_still_base_is_differential_with_the_means_kept_once(knock):
    """Bound (the daemon), the still part's data are two-position's first position with its
    guard FIFO: nothing is accumulated twice, and the result is differential's on the same
    windows (to rounding: other chunks). ``knock``: a window that the classifier calls still
    but two-position does not (a 0.01 deg/s rotation for 1 s): from there the still part keeps
    its own means, from the still data up to that window."""
    wins = windows_of(still_blocks(4, 150.0, 10.0))
    if knock:
        w = wins[80]
        wins[80] = ImuBlock(w.t_s, w.gyro_rad_s + [0.0, 0.0, np.radians(0.01)], w.accel_mps2, w.valid)
    auto = bound_auto()
    updates = []
    spy(auto.still, "update", updates)
    for w in wins:
        auto.update_window(w, BaseMotion.STILL)
    sol = auto.solution()
    ref = make_aligner("differential", SITE, FOG)
    for w in wins:
        ref.update(w)
    ref_sol = ref.solution()
    assert sol.method_used == "differential" and sol.samples == ref_sol.samples == 150 * RATE
    assert abs(sol.heading_deg - ref_sol.heading_deg) < 1e-9
    assert sol.heading_sigma_deg == pytest.approx(ref_sol.heading_sigma_deg, rel=1e-9)
    if knock:
        assert auto.two.moving_windows >= 1 and not auto._shared
        assert sum(len(a[0]) for a in updates) == (150 - 80) * RATE  # its own from the knock on
    else:
        assert updates == [] and auto._shared


def test_two_position_tells_its_current_positions_size_without_forming_it():
    """auto's "not yet" on a shared still base reads this: it must be the accumulator's own
    (invalid samples dropped), every window, to the bit."""
    wins = windows_of(still_blocks(5, 40.0, 10.0))
    rng = np.random.default_rng(5)
    two = make_aligner("two-position", SITE, FOG)
    two.bind(WindowContext(RATE, 1.0, 60.0, 0.1, 1.0))
    for k, clean in enumerate(wins):
        valid = clean.valid & (rng.random(len(clean)) > 0.02)
        if k in (0, 7):
            valid[:3] = False  # the first samples of a window (and of the position) invalid
        w = ImuBlock(clean.t_s, clean.gyro_rad_s, clean.accel_mps2, valid)
        if k % 3:
            two.update_window(w, BaseMotion.STILL)
        else:
            two.update_still_windows(w, 1)
        acc = two.current_position()
        assert two.current_position_size() == (acc.n, acc.duration_s)
    assert two.moving_windows == 0 and acc.n > 0.9 * 40 * RATE


def test_the_daemon_hands_auto_its_still_windows_between_refinements_in_runs(tmp_path, monkeypatch):
    """Aligned, navigation off, nothing to decide: the pipeline gives auto the still windows
    up to the next refinement in one call (Pipeline._quiet), and it solves at the same
    samples with the same results as when every window goes on its own."""
    from gyroservice.config import load_config
    from gyroservice.engine.options import EngineOptions
    from gyroservice.engine.pipeline import Pipeline
    from tests.helpers.harness import write_config

    p = write_config(
        tmp_path,
        driver="kvh1750",
        url=str(tmp_path / "none.bin"),
        rate_hz=RATE,
        channel="t",
        duration_s=30.0,
        sensor="fog100",
        level="WARNING",
        extra="\n[navigation]\nenabled = false\n",
    )
    p.write_text(p.read_text().replace('method = "differential"', 'method = "auto"'))
    cfg = load_config(p)
    blocks = still_blocks(3, 150.0, 25.0)

    def run(in_runs):
        pipe = Pipeline(EngineOptions.from_config(cfg))
        if not in_runs:
            monkeypatch.setattr(pipe, "_quiet", lambda events, starts, k, done: k)
        runs, solves = [], []
        spy(pipe.aligner, "update_still_run", runs)
        real = pipe._solve

        def solve(anchor=None):
            real(anchor)
            solves.append((anchor, pipe.state, pipe.solution.heading_deg, pipe.solution.heading_sigma_deg))

        pipe._solve = solve
        for b in blocks:
            pipe.process(b)
        return pipe, runs, solves

    pipe, runs, solves = run(True)
    ref, ref_runs, ref_solves = run(False)
    assert ref_runs == [] and len(ref_solves) == 1 + (150 - 30) // 10
    # runs of up to the 9 windows between two refinements, all windows after the first solve
    assert runs and max(a[1] for a in runs) == 9
    assert sum(a[1] for a in runs) == 150 - 30 - len(solves) + 1
    assert [s[:2] for s in solves] == [s[:2] for s in ref_solves]
    np.testing.assert_allclose([s[2:] for s in solves], [s[2:] for s in ref_solves], rtol=0, atol=1e-9)
    assert (pipe.aligned_samples, pipe.state, pipe.progress) == (ref.aligned_samples, ref.state, ref.progress)


@pytest.mark.parametrize("every", [1, 4, 10])
def test_a_sharing_two_position_adds_its_fifo_to_the_means_once_and_a_turn_sees_them_as_without(
    monkeypatch, every
):
    """Sharing its first position (auto bound, on a still base), two-position puts the guard
    FIFO's windows into the position's means when asked for them (every ``every`` windows,
    as auto's solves), not into a copy each time: every sample enters the means once. The
    means asked for, the position handed over at the first motion, and the two-position
    solution after the turn are those of two-position without sharing (to rounding)."""
    import gyroservice.aligners.base as base_mod

    pose = Pose(SITE, 0.02, -0.03, np.radians(40.0))
    wins = windows_of(
        simulate_two_position(
            pose, ImuErrors.from_profile(FOG, np.random.default_rng(8)), RATE, 70.0, 120.0, 20.0, 60.0, seed=8
        )
    )
    verdicts = [
        BaseMotion.MOVING if np.degrees(np.linalg.norm(w.gyro_rad_s.mean(axis=0))) > 1.0 else BaseMotion.STILL
        for w in wins
    ]
    ctx = WindowContext(RATE, 1.0, 60.0, 0.1, 1.0)
    ref, sh = make_aligner("two-position", SITE, FOG), make_aligner("two-position", SITE, FOG)
    ref.bind(ctx)
    sh.bind(ctx)
    sh.share_position = True
    added, counting = [0], [False]  # samples into sh's means while it shares
    real_add = base_mod.MeanAccumulator.add

    def add(self, block):
        if counting[0]:
            added[0] += len(block)
        real_add(self, block)

    monkeypatch.setattr(base_mod.MeanAccumulator, "add", add)
    seen, asked = 0, 0
    for k, (w, v) in enumerate(zip(wins, verdicts, strict=False)):
        sharing = sh.share_position
        if sharing:
            want = ref.current_position()
        ref.update_window(w, v)
        counting[0] = sharing
        sh.update_window(w, v)
        counting[0] = False
        if sharing and sh.position_at_motion is not None:  # the first motion: the position before it
            got = sh.position_at_motion[0]
            assert got.n == want.n and np.allclose(got.gyro.mean, want.gyro.mean, rtol=0, atol=1e-15)
        if sh.share_position:
            seen += len(w)
            if k % every == 0:
                counting[0] = True
                got = sh.current_position()
                counting[0] = False
                want = ref.current_position()
                asked += 1
                assert (got.n, got.duration_s) == (want.n, want.duration_s)
                assert sh.current_position_size() == (want.n, want.duration_s) and sh.samples == ref.samples
                np.testing.assert_allclose(got.estimate().gyro_rad_s, want.estimate().gyro_rad_s, rtol=1e-12)
    assert asked > 5 and sh.position_at_motion is not None and not sh.share_position
    # asked less often than guard_s: each sample once, and at the motion the FIFO windows that
    # had left it since the last ask once more (into the means without them); a copy per ask
    # would add guard_s per ask. Asked more often: at most twice (as the copy)
    fifo_n = (sh.guard_s + 1) * RATE  # the FIFO and the window that leaves it
    assert seen <= added[0] <= (seen if every > sh.guard_s else 2 * seen) + fifo_n
    assert (sh.turns_seen, sh.windows, sh.moving_windows, sh.samples) == (
        1,
        ref.windows,
        ref.moving_windows,
        ref.samples,
    )
    a, b = ref.solution(), sh.solution()
    assert abs(a.heading_deg - b.heading_deg) < 1e-9 and a.heading_sigma_deg == pytest.approx(
        b.heading_sigma_deg, rel=1e-9
    )

"""Method ``auto``: the method that fits the base motion, chosen from the classifier's verdicts.

It composes the installed aligners (no numerics of its own) and feeds them in parallel:

- ``still`` (default ``differential``, option ``still_method``): the STILL windows of the current
  still period; any other window restarts it (as it would restart that method alone);
- ``two-position``: every window with its verdict (it segments positions and turns itself);
- ``sway``: every window except a *definite* MOVING one (a turn, a tilt, an acceleration
  the classifier's horizon has seen), which restarts it. A provisional MOVING window (the
  classifier's horizon is not yet full, or the motion has not lasted) stays in sway's
  window, so that sway has seen the whole window once the base is judged swaying.
  Sway is fed lazily: while every window since its restart is STILL, the windows are only
  kept, the last ``sway_lookback_s`` of them (bounded memory), and handed to sway at the
  first window that is not STILL. A base that stays still therefore costs what its still
  method costs (sway's strapdown and filter are most of auto's cost otherwise), and sway,
  once needed, has seen up to ``sway_lookback_s`` of the still part before.

The still parts are fed lazily too (docs/reports/perf.md, "auto on a still base"): STILL windows wait in
a bounded queue and go to the still part and to two-position in runs (two-position tests a run in
one pass); offline the still part gets the caller's blocks whole (on a still file the result is the
still method's on the same blocks, to the bit); bound, until the first motion, the still part's
means are two-position's first position with its guard FIFO (kept once: the FIFO's windows
enter the position's means at a solve, and only once); a solution is computed once per state of
the data, and "not yet" is told before solving. The daemon hands the still windows between two
refinements in one call (:meth:`update_still_run`).

The solution, in this order (it never answers from a fragment: all the data since the last
real motion, a definite MOVING window, with the method that fits the base it saw):

1. a window that was not STILL since sway's last restart (SWAYING, or a provisional MOVING:
   the base was seen disturbed, and the still part has only the data since the last
   disturbance): ``sway`` (the attitude at the latest sample) on all of it. A base that goes
   from still to swaying mid-alignment therefore switches to sway without a restart: sway
   has seen the still part too, up to ``sway_lookback_s`` (it works on a still base), and
   the static result is dropped;
2. a turn between two still positions, with the second long enough: ``two-position``;
3. otherwise the still windows: ``still_method``.

``differential`` is the default still method. In docs/reports/bench/report.md every static method
has the same heading RMS over the paper's scenarios (they share the robust means) and the
same sigma coverage; fine adds sigmas to its bias estimates. On data whose means show a
drift, though, fine weights the residuals with the drift term of the means' covariance and
its heading moves away from the others', either way (docs/reports/bench/auto.md, 120 fog100
runs: up to 0.13 deg in one run, RMS 0.1 % below differential's; the 12 runs of
tests/test_auto.py: 6.7 % above, one run 0.06 deg worse with a 0.14 deg sigma), while
coarse and differential agree to 1e-6 deg.
Differential was the default before auto: on a still base auto gives exactly its result
(bias estimates included), so a still-base user sees no change.

Every solution says what it rests on: ``details["auto"]`` has ``data_used_s`` (two-position:
its two still windows), ``window_s`` (the data received since the reset: offline the file)
and ``last_motion`` (time and reason of the last definite MOVING window). Offline an answer
from less than ``FRAGMENT_MIN_FRACTION`` of the window is refused, naming the seconds and
the motion ("only 36 of 240 s usable after the last real motion at t=219.01 s (...)").

Bound to a caller's classifier (the daemon: :meth:`bind`, then :meth:`update_window`) it
is self-paced: "not yet" until the chosen part has ``duration_s`` of data (two-position:
its second position, duration_s / 2). Offline (``update``, ``gyroservice align``) it
classifies the windows itself with a :class:`~gyroservice.stationarity.StationarityMonitor`
and uses all the data. The solution's ``method`` is ``auto``; ``method_used`` names the part.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from typing import TYPE_CHECKING, Annotated, Any, Literal

from ..ranges import Bounded
from ..earth import Site
from ..samples import ImuBlock
from ..state import BaseMotion
from ..stationarity import StationarityMonitor, WindowCutter
from ..errors import AlignmentError
from .base import (Aligner, AlignerOptions, MeanAccumulator, Solution, Window, WindowContext,
                   make_aligner)
from .coarse import StaticAligner
from .two_position import TwoPositionAligner

if TYPE_CHECKING:
    from ..sensor_profile import SensorProfile

#: Still or swaying windows go in; moving ones neither restart nor enter (the parts decide).
AUTO = Window(frozenset({BaseMotion.STILL, BaseMotion.SWAYING}), through_motion=True, self_paced=True)
#: STILL windows wait until this many samples are together, then go to the parts in one call
#: each (numpy's per-call cost dominates at 100-1000 samples a window); bounded: 16 s at
#: 1 kHz, 1 MB: more than the daemon's 10 s between refinements, so that on a still base the
#: windows go on once per refinement. Any other window, any solution and (offline) the end of
#: each block hand them over.
STILL_BATCH_N = 16384
#: offline, the queue is handed over at the end of a block once it has this many samples
OFFLINE_BATCH_N = 1024
#: Offline, an answer from less than this fraction of the window (the data given) is refused:
#: the heading's noise falls as 1/sqrt(T), so a quarter of the window doubles the sigma the
#: window could give, and what was left out (a turn, travel) is more than the answer saw.
FRAGMENT_MIN_FRACTION = 0.25


class AutoOptions(AlignerOptions):
    """``[alignment.auto]``. max_rate_dps and max_vibration_mg are the offline classifier's
    limits (the daemon's come from [stationarity])."""

    #: the method used on a still base
    still_method: Literal["differential", "coarse", "coarse-direct", "fine"] = "differential"
    max_rate_dps: Annotated[float, Bounded(1e-4, 100, "deg/s")] = 0.1
    max_vibration_mg: Annotated[float, Bounded(1e-3, 1_000, "mg")] = 1.0
    #: still data kept for sway while the base is still (handed to it when the base sways):
    #: at 1 kHz, 57 bytes per sample, 300 s are 17 MB
    sway_lookback_s: Annotated[float, Bounded(0.0, 3600, "s")] = 300.0
    #: the offline classifier's mean tests at the noise the data show (False: the fixed limits above)
    noise_limits: bool = True


class AutoAligner(Aligner):
    """Still -> ``still_method`` (differential), a turn between two still positions -> two-position,
    swaying -> sway (module docstring)."""

    name = "auto"
    Options = AutoOptions
    needs = AUTO

    def __init__(self, site: Site, profile: SensorProfile | None = None, options: AutoOptions | None = None) -> None:
        o: AutoOptions = self.checked_options(options)
        self.noise_limits = bool(o.noise_limits)
        self.still_method = o.still_method
        self.sway_lookback_s = float(o.sway_lookback_s)
        self.max_rate_dps, self.max_vibration_mg = float(o.max_rate_dps), float(o.max_vibration_mg)
        self._context: WindowContext | None = None
        self._bound = False
        super().__init__(site, profile, o)

    def bind(self, context: WindowContext) -> None:
        """The caller classifies the windows: :meth:`update_window` only; self-paced on
        ``context.duration_s``."""
        self._context = context
        self._bound = True
        self.reset()

    def reset(self) -> None:
        self.still = make_aligner(self.still_method, self.site, self.profile)
        self.two = make_aligner("two-position", self.site, self.profile)
        self.sway = make_aligner("sway", self.site, self.profile)
        if self._context is not None:
            self.two.bind(self._context)
        # bound, from a reset until the first motion either sees, the still part's data are
        # two-position's first position with its guard FIFO: not accumulated twice (_hand_over)
        two = self.two
        self._shared = self._bound and isinstance(self.still, StaticAligner) and isinstance(two, TwoPositionAligner)
        if self._shared and isinstance(two, TwoPositionAligner):
            two.share_position = True
        self._swaying = False  # a SWAYING window since sway's last restart
        # still windows not yet handed to sway (every window since its restart was STILL)
        self._lookback: deque[tuple[ImuBlock, int]] = deque()  # runs of whole windows, with their count
        self._lookback_n = 0
        self._lookback_cap: float | None = None  # samples in sway_lookback_s
        self._sway_live = False  # a window that was not STILL since sway's restart: fed directly
        self._cutter: WindowCutter | None = None  # offline: the own classifier's windows
        # offline: samples of the open (incomplete) window sway already has (solution())
        self._ahead = {"sway": 0}
        # STILL windows not yet handed to two-position (and, bound, to the still part)
        self._queue: list[ImuBlock] = []  # runs of whole windows
        self._queue_n = 0
        self._queue_count = 0  # windows in the queue
        # offline: the still part gets the caller's blocks as they came (so that on a still
        # base its result is the still method's fed the same blocks, to the bit), each once
        # all its samples are judged STILL. (absolute start, block), oldest first:
        self._pieces: deque[tuple[int, ImuBlock]] = deque()
        self._in_n = 0  # samples received
        self._judged_n = 0  # samples in judged windows
        self._still_from = 0  # the first sample of the current still period
        self._still_fed = 0  # the still part has the samples before this one
        self.verdicts = {v.value: 0 for v in BaseMotion}
        self.last_verdict: BaseMotion | None = None
        self._solved: Solution | None = None  # the solution of the data so far (None: not yet solved)
        self._window_n = 0  # samples received since the reset (the window)
        self._dt_s: float | None = None  # sample interval
        self._t_first_s: float | None = None
        self._last_motion: tuple[float, str] | None = None  # (t s, reason) of the last definite MOVING
        self._disturbed = False  # a window neither STILL nor definite MOVING since sway's restart

    @property
    def samples(self) -> int:
        self._hand_over()
        self._materialise_still()
        return max(self.still.samples, self.two.samples, self.sway.samples)

    # ---------------------------------------------------------------- input
    def _count(self, block: ImuBlock) -> None:
        """The window's length: samples received since the reset, and the sample interval."""
        n = len(block)
        if self._t_first_s is None and n:
            self._t_first_s = float(block.t_s[0])
        if self._dt_s is None and n > 1:
            dt = float(block.t_s[-1] - block.t_s[0]) / (n - 1)
            self._dt_s = dt if dt > 0 else None
        self._window_n += n

    def update_window(self, window: ImuBlock, verdict: BaseMotion, provisional: bool = False,
                      reason: str | None = None) -> None:
        """One classifier window with its verdict; ``provisional``: a MOVING verdict the
        classifier's horizon could not yet confirm; ``reason``: the classifier's, for messages."""
        if len(window) == 0:
            return
        if verdict is BaseMotion.STILL:
            if self._cutter is None:
                self._count(window)
            self._still_windows(window, 1)
            return
        if self._cutter is None:
            self._count(window)
        self._solved = None
        self.verdicts[verdict.value] += 1
        self.last_verdict = verdict
        self._restart("still")  # the queued windows go to two-position only
        if verdict is BaseMotion.MOVING and not provisional:
            self._restart("sway")
            self._swaying = False
            self._disturbed = False
            self._last_motion = (float(window.t_s[0]), reason or "a turn or travel")
        else:
            self._disturbed = True
            self._sway_goes_live()
            self._feed_sway(window)
            self._swaying |= verdict is BaseMotion.SWAYING
        self.two.update_window(window, verdict)

    def update_still_run(self, run: ImuBlock, count: int) -> None:
        """``count`` consecutive STILL windows (``run``) in one call: as many :meth:`update_window`."""
        if count > 0 and len(run):
            self._count(run)
            self._still_windows(run, count)

    def _still_windows(self, run: ImuBlock, count: int) -> None:
        """``count`` consecutive STILL windows (``run``): queued for the still part and
        two-position, kept for sway's look-back (or, sway live, fed to it window by window)."""
        self._solved = None
        self.verdicts[BaseMotion.STILL.value] += count
        self.last_verdict = BaseMotion.STILL
        self._queue.append(run)
        self._queue_n += len(run)
        self._queue_count += count
        if not self._sway_live:
            self._keep_for_sway(run, count)
        else:
            wn = len(run) // count
            for k in range(count):
                self._feed_sway(run.select(slice(k * wn, (k + 1) * wn)) if count > 1 else run)
        if self._queue_n >= STILL_BATCH_N:
            self._hand_over()

    def _sway_goes_live(self) -> None:
        """A window that is not STILL since sway's restart: the look-back goes to sway."""
        if self._sway_live:
            return
        self._sway_live = True
        if self._lookback:
            self.sway.update(ImuBlock.concat([b for b, _ in self._lookback]))
            self._lookback.clear()
            self._lookback_n = 0

    def _hand_over(self, still: bool = True) -> None:
        """The queued STILL windows to two-position (one run) and, bound, to the still part."""
        if not self._queue:
            return
        run = self._queue[0] if len(self._queue) == 1 else ImuBlock.concat(self._queue)
        count = self._queue_count
        self._queue, self._queue_n, self._queue_count = [], 0, 0
        if still and self._cutter is None and not self._shared:
            self.still.update(run)
        two = self.two
        w0 = getattr(two, "windows", 0)
        wn = len(run) // count
        if isinstance(two, TwoPositionAligner) and len(run) % count == 0:
            two.update_still_windows(run, count)
        else:
            for k in range(count):
                two.update_window(run.select(slice(k * wn, (k + 1) * wn)), BaseMotion.STILL)
        if self._shared and isinstance(two, TwoPositionAligner) and two.position_at_motion is not None:
            # two-position saw motion in a window the classifier called still: from here on
            # the still part has its own means, from the still data up to that window
            acc, before = two.position_at_motion
            two.position_at_motion = None
            self._shared = False
            if still and isinstance(self.still, StaticAligner):
                self.still.acc = acc
                self.still.update(run.select(slice((before - w0) * wn, None)))

    def _materialise_still(self) -> None:
        """Shared: the still part's means are two-position's current position (a copy)."""
        if self._shared and isinstance(self.still, StaticAligner) and isinstance(self.two, TwoPositionAligner):
            self.still.acc = self.two.current_position()

    def _feed_pieces(self, upto: int) -> None:
        """Offline: the caller's blocks up to sample ``upto`` (all of them: ``self._in_n``)
        to the still part, whole, from the current still period's start."""
        while self._pieces:
            start, block = self._pieces[0]
            end = start + len(block)
            if end <= self._still_from:  # before the last motion
                self._pieces.popleft()
                continue
            if end > upto:
                break
            lo = max(self._still_from, self._still_fed) - start
            if lo < len(block):
                self.still.update(block.select(slice(lo, None)) if lo > 0 else block)
                self._still_fed = end
            if end > self._judged_n:  # not all judged (a solution's tail): kept, for a restart
                break
            self._pieces.popleft()

    def _feed_sway(self, window: ImuBlock) -> None:
        skip, self._ahead["sway"] = self._ahead["sway"], 0
        self.sway.update(window.select(slice(skip, None)) if skip else window)

    def _keep_for_sway(self, run: ImuBlock, count: int) -> None:
        """Still windows for sway's look-back: the newest ``sway_lookback_s`` are kept
        (whole windows; the oldest go first; at least one)."""
        n = len(run)
        self._lookback.append((run, count))
        self._lookback_n += n
        if self._lookback_cap is None and n > 1:  # samples in sway_lookback_s, from the first run
            dt = float(run.t_s[-1] - run.t_s[0]) / (n - 1)
            self._lookback_cap = self.sway_lookback_s / dt if dt > 0 else None
        cap = self._lookback_cap
        while cap is not None and self._lookback:
            oldest, k = self._lookback[0]
            wn = len(oldest) // k
            # the oldest windows that can go with the newest cap samples still kept
            drop = min(k if len(self._lookback) > 1 else k - 1, int((self._lookback_n - cap) // wn))
            if drop <= 0:
                break
            self._lookback_n -= drop * wn
            if drop == k:
                self._lookback.popleft()
                continue
            self._lookback[0] = (oldest.select(slice(drop * wn, None)), k - drop)
            break

    def _restart(self, part: str) -> None:
        if part == "sway":
            self._lookback.clear()
            self._lookback_n = 0
            self._sway_live = False
            self._ahead["sway"] = 0
        else:
            self._hand_over(still=False)
            self._still_from = self._still_fed = self._judged_n
            if self._shared:  # the still period ends here; two-position's position too
                self._shared = False
                if isinstance(self.two, TwoPositionAligner):
                    self.two.stop_sharing()
                    self.two.position_at_motion = None
        aligner = getattr(self, part)
        if aligner.samples:
            aligner.reset()

    def update(self, block: ImuBlock) -> None:
        """Offline: classify the stream with an own monitor (the caller's limits), then as
        :meth:`update_window`."""
        if self._bound:
            raise TypeError("auto: bound to a caller's windows: feed update_window()")
        if len(block) == 0:
            return
        self._solved = None  # the tail changes too
        if self._cutter is None:
            if len(block) < 2:
                raise AlignmentError("auto: the first block needs at least 2 samples (to know the sample interval)")
            dt = float(block.t_s[1] - block.t_s[0])
            if not dt > 0:
                raise AlignmentError("auto: time stamps do not increase")
            rate_hz = 1.0 / dt
            monitor = StationarityMonitor(rate_hz, self.profile, self.max_rate_dps, self.max_vibration_mg,
                                          noise_limits=self.noise_limits)
            self._cutter = WindowCutter(monitor)
            self.two.bind(WindowContext(rate_hz, monitor.window_dt_s, 0.0, self.max_rate_dps, self.max_vibration_mg))
        self._pieces.append((self._in_n, block))
        self._in_n += len(block)
        self._count(block)
        for win, count, ev in self._cutter.feed_runs(block):
            self._judged_n += len(win)
            if ev is None:
                self._still_windows(win, count)
            else:
                self.update_window(win, ev.verdict, ev.provisional, ev.reason)
        self._feed_pieces(self._judged_n)
        if self._queue_n >= OFFLINE_BATCH_N:  # the run is the block: no need to pin it longer
            self._hand_over()

    # ---------------------------------------------------------------- output
    def _needed_s(self, part: str) -> float:
        if self._context is None:
            return 0.0
        return self._context.duration_s / 2 if part == "two-position" else self._context.duration_s

    def _not_yet(self, part: Aligner, seconds: float) -> None:
        need = self._needed_s(part.name)
        if seconds < need:
            raise AlignmentError(f"auto ({part.name}): {seconds:.0f} of {need:.0f} s seen: the answer comes after "
                                 f"{need - seconds:.0f} s more of data in place")

    def solution(self) -> Solution:
        """The part's solution (module docstring). Computed once per state of the data: the
        daemon asks twice per window (is it ready, then the solve), and "not yet" is told
        from the still part's data length before any solving."""
        if self._solved is None:
            self._solved = self._solve()
        return self._solved

    def _solve(self) -> Solution:
        two = self.two
        if self._shared and self._context is not None and isinstance(two, TwoPositionAligner):
            # before the first motion nothing but the still part can answer: "not yet" from the
            # still data's length (two-position's position, its FIFO and the queue), before
            # anything is handed over (the daemon asks on every window until it is aligned)
            n, still_s = two.current_position_size(self._queue)
            if n:
                self._not_yet(self.still, still_s)
        self._hand_over()
        if self._swaying or self._disturbed:
            # a disturbed base since the last real motion: the attitude-integrating method on
            # all of it (the still part has only the data since the last disturbance)
            self._tail("sway")
            sol = self.sway.solution()
            self._not_yet(self.sway, sol.duration_s)
            return self._as_auto(sol, "swaying base" if self._swaying else
                                 "disturbed base (motion without a turn or travel since the last real motion)")
        why = []
        if getattr(self.two, "turns_seen", 0):
            try:
                sol = self.two.solution()
                return self._as_auto(sol, "a turn between two still positions")
            except AlignmentError as exc:
                why.append(str(exc))
        shared = self._shared and isinstance(two, TwoPositionAligner)
        if shared and isinstance(two, TwoPositionAligner):
            n_still, still_s = two.current_position_size()
        else:
            n_still = self.still.samples
        if n_still:
            if self._cutter is not None and self._cutter.monitor.last_verdict is BaseMotion.STILL:
                self._feed_pieces(self._in_n)  # the file's tail too
            acc = getattr(self.still, "acc", None)
            # "not yet": its solution's duration_s, without solving (nor, shared, forming the means)
            if shared:
                self._not_yet(self.still, still_s)
                self._materialise_still()
            elif isinstance(acc, MeanAccumulator):
                self._not_yet(self.still, acc.duration_s)
            sol = self.still.solution()
            self._not_yet(self.still, sol.duration_s)
            return self._as_auto(sol, "still base")
        if self.last_verdict is BaseMotion.MOVING:
            why.insert(0, "the base is moving: the still part restarts on motion, sway on a turn, list or acceleration")
        raise AlignmentError("auto: no still or swaying data yet" + (f" ({'; '.join(why)})" if why else ""))

    def _tail(self, part: str) -> None:
        """Offline: the samples after the last whole window go to the chosen part too (all
        of the file is used; sway's solution is the attitude at its last sample)."""
        tail = None if self._cutter is None else self._cutter.tail
        if tail is not None and len(tail) > self._ahead[part]:
            getattr(self, part).update(tail.select(slice(self._ahead[part], None)))
            self._ahead[part] = len(tail)

    @property
    def window_s(self) -> float:
        """Seconds of data received since the reset (offline: the file; bound: since the
        alignment (re)started)."""
        return self._window_n * (self._dt_s or 0.0)

    def _as_auto(self, sol: Solution, why: str) -> Solution:
        window_s = max(self.window_s, sol.duration_s)
        details: dict[str, Any] = dict(sol.details)
        # the seconds the answer rests on: two-position's two still windows (not the turn between)
        used_s = float(sol.duration_s)
        if "first_window_s" in details and "second_window_s" in details:
            used_s = float(details["first_window_s"]) + float(details["second_window_s"])
        details["auto"] = {"method_used": sol.method, "because": why, "verdicts": dict(self.verdicts),
                           "data_used_s": used_s, "window_s": window_s}
        if self._last_motion is not None:
            t, reason = self._last_motion
            details["auto"]["last_motion"] = {"t_s": t, "reason": reason}
        if self._cutter is not None and window_s > 0 and used_s < FRAGMENT_MIN_FRACTION * window_s:
            where = ""
            if self._last_motion is not None:
                t, reason = self._last_motion
                where = f" after the last real motion at t={t:.2f} s ({reason})"
            raise AlignmentError(
                f"auto ({sol.method}): only {used_s:.0f} of {window_s:.0f} s usable{where}: too little of the "
                f"window to answer (less than {FRAGMENT_MIN_FRACTION:.0%}); align the part after the motion on its own "
                "(a file that starts there), or record longer where the unit stays in place")
        return dataclasses.replace(sol, method=self.name, method_used=sol.method, details=details)

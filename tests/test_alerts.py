"""The alert set (gyroservice.engine.alerts): each alert raised and cleared with its
hysteresis, the acknowledge states; the alert sentences (gyroservice.wire.nmea0183_alerts)
read back by a parser written here from the public field layouts (IEC 61162-1 ALR, the
bridge-alert-management ALF / ALC / ARC / HBT, ACK / ACN in); the sender's cadence
(gyroservice.output.alerts_0183)."""

from __future__ import annotations

import calendar
import itertools
import math
from functools import reduce

import pytest

from gyroservice.engine import alerts as al
from gyroservice.integrity import Integrity, IntegrityRule, Verdict
from gyroservice.output.alerts_0183 import ALC_PERIOD_S, ALR_REPEAT_S, HBT_PERIOD_S, AlertSender
from gyroservice.state import DaemonState
from gyroservice.wire import nmea0183_alerts as wire
from tests.helpers.alert_sentences import lines, read

LIMIT = math.radians(0.5)
RULE = IntegrityRule(LIMIT, aiding_lost_after_s=10.0)
VALID = Integrity(Verdict.VALID)
INVALID = Integrity(Verdict.INVALID)
#: 2026-12-25 11:13:54.50 UTC
WALL = calendar.timegm((2026, 12, 25, 11, 13, 54)) + 0.5


def inputs(**kw) -> al.AlertInputs:
    base = dict(
        integrity=VALID, state=DaemonState.ALIGNED, sigma_rad=math.radians(0.1), sigma_limit_rad=LIMIT
    )
    base.update(kw)
    return al.AlertInputs(**base)  # type: ignore[arg-type]


def run(alerts: al.AlertSet, steps) -> list[tuple[float, str, str]]:
    """Feed ``(t_s, inputs)`` pairs; the (t, name, change) of every event."""
    out = []
    for t, inp in steps:
        out += [(t, e.spec.name, e.change.value) for e in alerts.evaluate(inp, t, WALL + t)]
    return out


# ------------------------------------------------------------ the alert set
def test_the_identifiers_are_unique_and_fit_alr_and_alf() -> None:
    ids = [s.alert_id for s in al.ALERTS]
    assert len(set(ids)) == len(ids) and all(1 <= i <= 999 for i in ids)
    assert {s.name for s in al.ALERTS} == {"heading_lost", "heading_degraded", "aiding_lost", "sensor_fault"}
    with pytest.raises(ValueError):
        al.AlertSet([al.HEADING_LOST, al.AlertSpec(1, "dup", "DUP", al.Priority.CAUTION)])
    with pytest.raises(ValueError):
        al.AlertSpec(5, "long", "A TEXT FAR TOO LONG", al.Priority.CAUTION)


def test_no_heading_before_the_first_one_is_no_alert_but_a_lost_one_is() -> None:
    a = al.AlertSet()
    aligning = inputs(integrity=INVALID, state=DaemonState.ALIGNING, sigma_rad=None)
    assert run(a, [(t, aligning) for t in range(0, 30)]) == []  # aligning is not a failure
    events = run(a, [(30.0, inputs()), (31.0, inputs(integrity=INVALID, state=DaemonState.MOTION))])
    assert events == [(31.0, "heading_lost", "raised")]
    lost = a.get(al.HEADING_LOST.alert_id)
    assert lost is not None and lost.state is al.AlertState.ACTIVE_UNACKNOWLEDGED
    assert lost.reason is not None and "MOTION" in lost.reason


def test_a_fault_state_raises_heading_lost_at_once() -> None:
    a = al.AlertSet()
    assert run(a, [(0.0, inputs(integrity=INVALID, state=DaemonState.FAULT))]) == [
        (0.0, "heading_lost", "raised")
    ]


def test_a_flickering_verdict_does_not_flap_the_alert() -> None:
    """Heading back for less than clear_after_s between losses: raised once, cleared once,
    clear_after_s after the last loss."""
    a = al.AlertSet()
    steps = [(0.0, inputs())]
    for k in range(20):  # 0.5 s lost, 0.5 s back, for 20 s
        steps.append((1.0 + k, inputs(integrity=INVALID, state=DaemonState.MOTION)))
        steps.append((1.5 + k, inputs()))
    steps += [(t, inputs()) for t in (25.0, 30.0, 31.0, 35.0)]
    events = run(a, steps)
    clear_at = 20.5 + al.HEADING_LOST.clear_after_s  # back for good at 20.5 s
    assert events == [
        (1.0, "heading_lost", "raised"),
        (next(t for t, _ in steps if t >= clear_at), "heading_lost", "cleared"),
    ]


def test_degraded_waits_its_raise_time_and_clears_below_the_band() -> None:
    a = al.AlertSet()
    high, mid, low = LIMIT * 1.5, LIMIT * 0.95, LIMIT * 0.8
    est = Integrity(Verdict.ESTIMATED, "sigma")
    steps = [(t, inputs(integrity=est, sigma_rad=high)) for t in (0.0, 2.0, 4.9)]
    assert run(a, steps) == []  # not yet raise_after_s
    assert run(a, [(5.0, inputs(integrity=est, sigma_rad=high))]) == [(5.0, "heading_degraded", "raised")]
    # below the limit but inside the hysteresis band: still degraded, however long
    assert run(a, [(t, inputs(sigma_rad=mid)) for t in (10.0, 30.0, 60.0)]) == []
    events = run(a, [(t, inputs(sigma_rad=low)) for t in (61.0, 70.0, 71.0)])
    assert events == [(71.0, "heading_degraded", "cleared")]
    degraded = a.get(al.HEADING_DEGRADED.alert_id)
    # a warning goes back to normal when its cause goes, acknowledged or not
    assert degraded is not None and degraded.state is al.AlertState.NORMAL


def test_aiding_lost_only_with_aiding_configured() -> None:
    a = al.AlertSet()
    old = inputs(aiding_age_s=11.0, aiding_lost_after_s=None)
    assert run(a, [(0.0, old), (100.0, old)]) == []
    lost = inputs(aiding_age_s=11.0, aiding_lost_after_s=10.0)
    back = inputs(aiding_age_s=0.5, aiding_lost_after_s=10.0)
    assert run(a, [(1.0, lost), (2.0, back), (11.9, back), (12.0, back)]) == [
        (1.0, "aiding_lost", "raised"),
        (12.0, "aiding_lost", "cleared"),
    ]


def test_a_new_fault_holds_sensor_fault_and_a_reset_count_is_none() -> None:
    a = al.AlertSet()
    hold = al.FAULT_HOLD_S + al.SENSOR_FAULT.clear_after_s
    events = run(
        a,
        [
            (0.0, inputs(bias_steps=0)),
            (5.0, inputs(bias_steps=1)),
            (5.0 + al.FAULT_HOLD_S - 1.0, inputs(bias_steps=1)),
            (5.0 + al.FAULT_HOLD_S, inputs(bias_steps=1)),
            (5.0 + hold - 0.1, inputs(bias_steps=1)),
            (5.0 + hold, inputs(bias_steps=1)),
            (200.0, inputs(bias_steps=0)),  # the detector was reset with the alignment
            (201.0, inputs(bias_steps=0, driver_faults=2)),
        ],
    )
    assert events == [
        (5.0, "sensor_fault", "raised"),
        (5.0 + hold, "sensor_fault", "cleared"),
        (201.0, "sensor_fault", "raised"),
    ]


@pytest.mark.parametrize("cause", [{"silent": True}, {"stalled": True}])
def test_a_silent_or_stalled_input_is_a_sensor_fault(cause) -> None:
    a = al.AlertSet()
    events = run(a, [(0.0, inputs()), (1.0, inputs(**cause)), (2.0, inputs()), (12.0, inputs())])
    assert events == [(1.0, "sensor_fault", "raised"), (12.0, "sensor_fault", "cleared")]
    assert a.get(al.SENSOR_FAULT.alert_id).reason == f"input {next(iter(cause))}"  # type: ignore[union-attr]


def test_an_alarm_rectified_unacknowledged_waits_for_its_acknowledgement() -> None:
    a = al.AlertSet()
    run(a, [(0.0, inputs()), (1.0, inputs(integrity=INVALID, state=DaemonState.MOTION))])
    lost = a.get(al.HEADING_LOST.alert_id)
    assert lost is not None
    rev_raised = lost.revision
    run(a, [(2.0, inputs()), (12.0, inputs())])
    assert lost.state is al.AlertState.RECTIFIED_UNACKNOWLEDGED and lost.revision == rev_raised + 1
    assert a.acknowledge(99, 13.0) is None  # no such alert
    ev = a.acknowledge(lost.alert_id, 13.0)
    assert ev is not None and ev.change is al.Change.ACKNOWLEDGED and lost.state is al.AlertState.NORMAL
    assert a.acknowledge(lost.alert_id, 14.0) is None  # nothing left to acknowledge
    # acknowledged while active: active-acknowledged, then normal when the cause goes
    run(a, [(20.0, inputs(integrity=INVALID, state=DaemonState.MOTION))])
    assert lost.state is al.AlertState.ACTIVE_UNACKNOWLEDGED
    a.acknowledge(lost.alert_id, 21.0)
    assert lost.state is al.AlertState.ACTIVE_ACKNOWLEDGED
    run(a, [(22.0, inputs()), (32.0, inputs())])
    assert lost.state is al.AlertState.NORMAL


def test_the_revision_counter_wraps_from_99_to_1() -> None:
    a = al.AlertSet()
    lost = a.get(al.HEADING_LOST.alert_id)
    assert lost is not None
    t = 0.0
    revisions = []
    while len(revisions) < 60:  # raise, ack: two changes a round
        run(a, [(t, inputs(integrity=INVALID, state=DaemonState.FAULT))])
        a.acknowledge(lost.alert_id, t)
        revisions.append(lost.revision)
        run(a, [(t + 1, inputs()), (t + 12, inputs())])
        t += 20.0
    assert max(revisions) <= 99 and min(revisions) >= 1
    assert any(b < a_ for a_, b in itertools.pairwise(revisions))  # it wrapped


def test_status_lists_every_alert_with_its_state() -> None:
    a = al.AlertSet()
    run(a, [(0.0, inputs()), (1.0, inputs(integrity=INVALID, state=DaemonState.MOTION))])
    st = {s["name"]: s for s in a.status(4.0)}
    assert set(st) == {s.name for s in al.ALERTS}
    assert st["heading_lost"] == {
        "id": al.HEADING_LOST.alert_id,
        "name": "heading_lost",
        "state": "active_unacknowledged",
        "since_s": 3.0,
        "acknowledged": False,
        "priority": "alarm",
        "reason": st["heading_lost"]["reason"],
    }
    assert st["heading_lost"]["reason"]
    assert st["aiding_lost"]["state"] == "normal" and st["aiding_lost"]["since_s"] is None
    assert st["aiding_lost"]["acknowledged"] is True and st["aiding_lost"]["reason"] is None


# ------------------------------------------------------------ the sentences
def test_alr_fields() -> None:
    f = read(wire.alr("HE", WALL, 1, True, False, "HEADING LOST"))
    assert f == {
        "talker": "HE",
        "type": "ALR",
        "time": "111354.50",
        "alarm_id": "001",
        "condition": "A",
        "ack": "V",
        "text": "HEADING LOST",
    }
    f = read(wire.alr("HE", None, 42, False, True, "X"))
    assert (f["time"], f["alarm_id"], f["condition"], f["ack"]) == ("", "042", "V", "A")
    with pytest.raises(ValueError):
        wire.alr("HE", WALL, 1000, True, False, "X")
    with pytest.raises(ValueError):
        wire.alr("HE", WALL, 1, True, False, "A,B")  # a delimiter in the text


def test_alf_alc_arc_hbt_fields() -> None:
    f = read(
        wire.alf(
            "HE", WALL, category="B", priority="W", state="V", alert_id=2, revision=7, text="HDG DEGRADED"
        )
    )
    assert (f["total"], f["number"], f["time"], f["category"], f["priority"], f["state"]) == (
        "1",
        "1",
        "111354.50",
        "B",
        "W",
        "V",
    )
    assert (f["manufacturer"], f["alert_id"], f["instance"], f["revision"], f["escalation"], f["text"]) == (
        "",
        "2",
        "",
        "7",
        "0",
        "HDG DEGRADED",
    )
    entries = [wire.AlcEntry(i, i + 10) for i in range(1, 5)]
    alc = [read(s) for s in wire.alc("HE", entries, message_id=3)]
    assert [(m["total"], m["number"], m["message_id"], m["count"]) for m in alc] == [
        ("02", "01", "03", "3"),
        ("02", "02", "03", "1"),
    ]
    assert [e for m in alc for e in m["entries"]] == [("", str(i), "", str(i + 10)) for i in range(1, 5)]
    empty = [read(s) for s in wire.alc("HE", [])]
    assert len(empty) == 1 and empty[0]["count"] == "0" and empty[0]["entries"] == []
    f = read(wire.arc("HE", WALL, 4, "S"))
    assert (f["alert_id"], f["command"], f["time"]) == ("4", "S", "111354.50")
    f = read(wire.hbt("HE", 60.0, False, 13))
    assert (f["interval_s"], f["status"], f["sequence"]) == ("60", "V", "3")
    with pytest.raises(ValueError):
        wire.alf("HE", WALL, category="B", priority="W", state="X", alert_id=2, revision=1, text="T")


def _with_checksum(body: str) -> str:
    cs = reduce(lambda a, b: a ^ b, body.encode("ascii"), 0)
    return f"${body}*{cs:02X}"


def test_ack_and_acn_are_read_and_others_are_not_ours() -> None:
    assert wire.parse_alert_command(_with_checksum("INACK,001")) == wire.AlertCommand("ACK", 1, "A")
    cmd = wire.parse_alert_command(_with_checksum("INACN,111354.50,,2,,Q,C"))
    assert cmd == wire.AlertCommand("ACN", 2, "Q", "", None)
    assert wire.parse_alert_command(_with_checksum("GPRMC,,V,,,,,,,,,,N")) is None
    with pytest.raises(ValueError):
        wire.parse_alert_command("$INACK,001*00")  # bad checksum
    with pytest.raises(ValueError):
        wire.parse_alert_command(_with_checksum("INACN,111354.50,,2,,X,C"))  # no such command
    with pytest.raises(ValueError):
        wire.parse_alert_command(_with_checksum("INACK,one"))


# ------------------------------------------------------------ the sender's cadence
def _lost(a: al.AlertSet, t: float) -> None:
    run(a, [(t - 1.0, inputs()), (t, inputs(integrity=INVALID, state=DaemonState.MOTION))])


def test_alr_on_every_change_and_every_30_s_while_not_normal() -> None:
    a = al.AlertSet()
    sender = AlertSender(a, "alr", "HE", wall_clock=lambda: WALL)
    assert sender.sentences(0.0) == ""  # nothing raised: nothing to say
    _lost(a, 5.0)
    got = lines(sender.sentences(5.0))
    assert [(m["alarm_id"], m["condition"], m["ack"]) for m in got] == [("001", "A", "V")]
    assert lines(sender.sentences(5.2)) == []  # said once
    a.acknowledge(al.HEADING_LOST.alert_id, 6.0)
    assert [(m["condition"], m["ack"]) for m in lines(sender.sentences(6.0))] == [("A", "A")]
    repeats = [t for t in range(7, 100) if lines(sender.sentences(float(t)))]
    assert repeats == [int(ALR_REPEAT_S * k) for k in (1, 2, 3)]  # the repeat grid from the first poll


def test_alf_on_change_alc_every_30_s_hbt_every_60_s_and_requests() -> None:
    a = al.AlertSet()
    sender = AlertSender(a, "alf", "HE", wall_clock=lambda: WALL)
    first = lines(sender.sentences(0.0))
    assert [m["type"] for m in first] == ["ALC", "HBT"] and first[0]["count"] == "0"
    assert first[1]["status"] == "A"
    _lost(a, 5.0)
    lost = a.get(al.HEADING_LOST.alert_id)
    assert lost is not None
    got = lines(sender.sentences(5.0))
    assert [(m["type"], m["alert_id"], m["state"], m["priority"], m["revision"]) for m in got] == [
        ("ALF", "1", "V", "A", str(lost.revision))
    ]
    by_t = {t: lines(sender.sentences(float(t))) for t in range(6, 130)}
    alc_at = [t for t, ms in by_t.items() if any(m["type"] == "ALC" for m in ms)]
    hbt_at = [t for t, ms in by_t.items() if any(m["type"] == "HBT" for m in ms)]
    assert alc_at == [int(ALC_PERIOD_S * k) for k in (1, 2, 3, 4)]
    assert hbt_at == [int(HBT_PERIOD_S * k) for k in (1, 2)]
    alc = next(m for m in by_t[30] if m["type"] == "ALC")
    assert alc["entries"] == [("", "1", "", str(lost.revision))]
    assert next(m for m in by_t[60] if m["type"] == "HBT")["status"] == "V"  # heading lost: not normal
    assert sender.request(al.HEADING_LOST.alert_id) and not sender.request(99)
    again = lines(sender.sentences(130.0))
    assert [(m["type"], m["alert_id"]) for m in again] == [("ALF", "1")]
    sender.refuse(1, "O")
    assert [(m["type"], m["command"]) for m in lines(sender.sentences(131.0))] == [("ARC", "O")]


def test_the_n2k_alert_pgns_carry_each_state_read_by_canboat() -> None:
    decoder = pytest.importorskip("nmea2000.decoder")
    from gyroservice.output.alerts_n2k import ALERT_REPEAT_S, N2kAlertSender
    from gyroservice.wire import nmea2000 as n2k
    from gyroservice.wire.candump import format_line

    dec = decoder.NMEA2000Decoder()

    def decoded(frames):
        out = []
        for f in frames:
            msg = dec.decode(format_line(n2k.to_can_message(f), "can0", 1.7e9))
            if msg is not None:
                fields = {x.id: x.value for x in msg.fields}
                out.append((msg.pgn if hasattr(msg, "pgn") else msg.PGN, fields))
        return out

    a = al.AlertSet()
    sender = N2kAlertSender(a, 0x1234_5678_9ABC_DEF0)
    assert sender.frames(0.0, 0x23) == []  # all normal: nothing
    _lost(a, 1.0)
    got = decoded(sender.frames(1.0, 0x23))
    assert [p for p, _ in got] == [126983, 126985]
    alert, text = got[0][1], got[1][1]
    assert (alert["alertId"], alert["alertType"], alert["alertCategory"], alert["alertState"]) == (
        1,
        "Alarm",
        "Navigational",
        "Active",
    )
    assert alert["dataSourceNetworkIdName"] == 0x1234_5678_9ABC_DEF0 and alert["alertOccurrenceNumber"] == 1
    assert alert["acknowledgeSupport"] == "No" and alert["thresholdStatus"] == "Threshold Exceeded"
    assert (text["alertTextDescription"], text["alertLocationTextDescription"]) == (
        "HEADING LOST",
        "gyrocompass",
    )
    a.acknowledge(al.HEADING_LOST.alert_id, 2.0)
    got = decoded(sender.frames(2.0, 0x23))
    assert (got[0][1]["alertState"], got[0][1]["acknowledgeStatus"]) == ("Acknowledged", "Yes")
    repeat = decoded(sender.frames(ALERT_REPEAT_S + 0.5, 0x23))
    assert [(p, f["alertState"]) for p, f in repeat] == [(126983, "Acknowledged")]
    # raised again, cleared unacknowledged: an alarm awaits its acknowledgement
    run(a, [(20.0, inputs()), (30.0, inputs())])
    sender.frames(30.0, 0x23)
    run(a, [(31.0, inputs(integrity=INVALID, state=DaemonState.MOTION)), (32.0, inputs()), (42.0, inputs())])
    got = decoded(sender.frames(42.0, 0x23))  # the change, and the 10 s repeat due as well
    assert [p for p, _ in got] == [126983, 126985, 126983]
    assert {(f["alertState"], f["alertOccurrenceNumber"]) for p, f in got if p == 126983} == {
        ("Awaiting Acknowledge", 2)
    }

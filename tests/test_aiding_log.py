"""The aiding log (gyroservice.aiding.inputs): lines written by AidingFeed read back by
read_aiding_log; ReplayedAiding hands entries on with their logged t_s once the pipeline
is past them, and cuts sample blocks right after an entry's sample."""

from __future__ import annotations

import can
import numpy as np

from gyroservice.aiding.inputs import AidingFeed, ReplayedAiding, n2k_source, nmea0183_source, read_aiding_log
from gyroservice.wire.nmea0183 import sentence

RMC = sentence("GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W").strip()


class _Pipe:
    def __init__(self, t_s):
        self.last_t_s = t_s
        self.got = []

    def aid(self, r):
        self.got.append(r)


def _write_log(path, entries):
    """entries: (t_s, frame or sentence) through AidingFeed as the daemon writes them."""
    lines = []
    feed = AidingFeed(lambda: pipe, lines.append, wall_clock=lambda: 1700000000.5)
    n2k, n0183 = n2k_source(), nmea0183_source()
    for t, item in entries:
        pipe = _Pipe(t)
        if isinstance(item, str):
            feed.sentence(n0183, item)
        else:
            feed.frame(n2k, item, "can0")
    path.write_text("\n".join(lines) + "\n")
    return lines


def test_log_round_trip_and_replay_stamps(tmp_path):
    t1 = 0.1 + 0.2  # 0.30000000000000004: the log keeps every bit
    frame = can.Message(
        arbitration_id=0x09F80203,
        data=bytes.fromhex("FFFCE151F600FFFF"),
        is_extended_id=True,
        timestamp=1700000000.25,
    )
    p = tmp_path / "aiding-x.log"
    lines = _write_log(p, [(t1, frame), (0.5, RMC), (0.7, frame)])
    assert lines[0] == "0.30000000000000004 (1700000000.250000) can0 09F80203#FFFCE151F600FFFF"
    assert lines[1] == f"0.5 (1700000000.500000) 0183 {RMC}"
    with p.open("a") as f:
        f.write("garbage line\n1.0 can0 123#AB\nnan (1.0) can0 123#AB\n")
    counts: dict = {}
    entries = list(read_aiding_log(p, counts))
    assert counts == {"malformed": 3, "too_long": 0}
    assert [e.t_s for e in entries] == [t1, 0.5, 0.7]
    assert entries[1].sentence == RMC and entries[0].message.arbitration_id == 0x09F80203

    pipe = _Pipe(None)
    rep = ReplayedAiding(pipe, iter(entries))
    t = np.array([0.2, t1, 0.4, 0.5, 0.6])
    assert rep.split_at(t) == 2  # up to and including the sample the first entry arrived at
    assert rep.deliver_due() == 0  # no sample processed yet
    pipe.last_t_s = 0.6  # a CAN batch that went past two entries
    assert rep.deliver_due() == 2
    assert [(r.t_s, r.source) for r in pipe.got] == [(t1, "n2k:129026"), (0.5, "0183:RMC"), (0.5, "0183:RMC")]
    assert rep.next_t_s == 0.7
    rep.deliver_rest()
    assert rep.next_t_s is None and pipe.got[-1].t_s == 0.7

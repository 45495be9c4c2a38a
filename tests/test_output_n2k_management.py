"""126996 Product Information, 126464 PGN lists and 59392 NAK: frames decoded with the
independent canboat-based ``nmea2000`` package, and the publisher's answers to ISO Requests
on a python-can virtual bus."""

from __future__ import annotations

import uuid

import can
import pytest

from gyroservice.integrity import Integrity, Verdict
from gyroservice.output import n2k_management as M  # noqa: N812  (short alias, used throughout)
from gyroservice.output.publisher import Nmea2000Publisher
from gyroservice.snapshot import Snapshot
from gyroservice.state import DaemonState
from gyroservice.wire import nmea2000 as n2k
from gyroservice.wire.candump import format_data_line

nmea2000_decoder = pytest.importorskip("nmea2000.decoder")

SA, PEER = 35, 0x50


def decode_all(frames):
    """Feed frames in order to one decoder; the messages it completes."""
    dec = nmea2000_decoder.NMEA2000Decoder()
    out = []
    for f in frames:
        m = dec.decode(format_data_line(f.arbitration_id, bytes(f.data), "can0", 1.0))
        if m is not None:
            out.append(m)
    return out


def fields(msg):
    return {f.id: f.value for f in msg.fields}


@pytest.mark.parametrize("n", [0, 1, 6, 7, 13, 134, 223])
def test_fast_packet_framing(n):
    payload = bytes(range(256))[:n]
    frames = M.fast_packet(M.PGN_PRODUCT_INFO, payload, SA, sequence=5)
    assert len(frames) == 1 + max(0, -(-(n - 6) // 7))
    assert all(len(f.data) == 8 and f.data[0] >> 5 == 5 for f in frames)
    assert [f.data[0] & 0x1F for f in frames] == list(range(len(frames)))
    assert frames[0].data[1] == n
    body = frames[0].data[2:] + b"".join(f.data[1:] for f in frames[1:])
    assert body[:n] == payload and set(body[n:]) <= {0xFF}
    with pytest.raises(ValueError):
        M.fast_packet(M.PGN_PRODUCT_INFO, bytes(224), SA, 0)


def test_product_information_decodes_independently():
    info = M.ProductInfo(model_version="KVH 1750 / kvh1750", serial_code="00108A", product_code=1234)
    frames = M.fast_packet(M.PGN_PRODUCT_INFO, info.payload(), SA, 2)
    assert len(info.payload()) == 134 and len(frames) == 20
    (msg,) = decode_all(frames)
    f = fields(msg)
    assert msg.PGN == 126996 and msg.source == SA
    assert (f["modelId"], f["softwareVersionCode"], f["modelVersion"], f["modelSerialCode"]) == (
        info.model_id,
        info.software_version,
        "KVH 1750 / kvh1750",
        "00108A",
    )
    assert f["productCode"] == 1234 and f["nmea2000Version"] == pytest.approx(2.1)
    assert f["certificationLevel"] is None and f["loadEquivalency"] == 0  # not certified, host-powered


def test_long_and_non_ascii_text_is_cut_and_replaced():
    info = M.ProductInfo(model_id="x" * 40, model_version="Kreisel\u00fcberwachung")
    (msg,) = decode_all(M.fast_packet(M.PGN_PRODUCT_INFO, info.payload(), SA, 0))
    assert fields(msg)["modelId"] == "x" * 32 and fields(msg)["modelVersion"] == "Kreisel?berwachung"


def test_pgn_lists_and_nak_decode_independently():
    r = M.RequestResponder(
        M.ProductInfo(), transmit_pgns=[127250, 127251, 65420], receive_pgns=[59904, 60928]
    )
    msgs = decode_all(r.respond(M.PGN_PGN_LIST, PEER, True, SA))
    assert [fields(m)["functionCode"] for m in msgs] == ["Transmit PGN list", "Receive PGN list"]
    lists = [[x["pgn"].value for x in fields(m)["##list##"]] for m in msgs]
    assert lists[0] == sorted([127250, 127251, 65420, 59392, 126464, 126996]) and lists[1] == [59904, 60928]
    (nak,) = decode_all(r.respond(129025, PEER, False, SA))
    assert nak.PGN == 59392 and nak.destination == PEER and nak.source == SA
    assert fields(nak)["control"] == "NAK" and fields(nak)["pgn"] == 129025
    assert r.respond(129025, PEER, True, SA) == []  # no NAK to a global request


def test_fast_packet_sequence_steps_per_message():
    r = M.RequestResponder(M.ProductInfo(), [], [])
    seqs = [r.respond(M.PGN_PRODUCT_INFO, PEER, True, SA)[0].data[0] >> 5 for _ in range(10)]
    assert seqs == [0, 1, 2, 3, 4, 5, 6, 7, 0, 1]


# ---------------------------------------------------------------- the publisher answering
@pytest.fixture
def bus():
    channel = f"mgmt-{uuid.uuid4().hex[:8]}"
    pub = Nmea2000Publisher(
        channel=channel, interface="virtual", source_address=SA, name=n2k.IsoName(unique_number=0x1092)
    )
    peer = can.Bus(interface="virtual", channel=channel)
    t = 0.0
    while t < 0.5:  # claim the address, settle
        pub.update(
            Snapshot(DaemonState.ALIGNED, 1.0, 0.0, 0.0, 0.0, 1.0, 100, 0.001), Integrity(Verdict.VALID)
        )
        pub.poll(t)
        t += 0.01
    while peer.recv(0.0) is not None:
        pass
    yield pub, peer
    pub.close()
    peer.shutdown()


def ask(pub, peer, pgn, destination, t=0.505):
    """Send an ISO Request from PEER, poll once at t (between the periodic slots), collect."""
    peer.send(n2k.to_can_message(n2k.encode_iso_request(pgn, source=PEER, destination=destination)))
    pub.poll(t)
    got = []
    while (m := peer.recv(0.0)) is not None:
        got.append(n2k.CanFrame(m.arbitration_id, bytes(m.data)))
    return got


def test_publisher_answers_product_information_and_pgn_list(bus):
    pub, peer = bus
    (msg,) = decode_all(f for f in ask(pub, peer, 126996, 255) if f.pgn == 126996)
    assert fields(msg)["modelSerialCode"] == "001092" and msg.source == SA
    msgs = decode_all(f for f in ask(pub, peer, 126464, SA, t=0.507) if f.pgn == 126464)
    tx = [x["pgn"].value for x in fields(msgs[0])["##list##"]]
    assert {127250, 127251, 127257, 126993, 60928, 65420, 126996, 126464, 59392} <= set(tx)


def test_publisher_naks_only_requests_addressed_to_it(bus):
    pub, peer = bus
    got = ask(pub, peer, 129025, SA)
    (nak,) = decode_all(f for f in got if f.pgn == 59392)
    assert nak.destination == PEER and fields(nak)["control"] == "NAK" and fields(nak)["pgn"] == 129025
    assert not [f for f in ask(pub, peer, 129025, 255, t=0.507) if f.pgn == 59392]
    assert not ask(pub, peer, 129025, 0x22, t=0.508)  # for somebody else: silence


def test_publisher_sends_a_requested_periodic_pgn_at_once(bus):
    pub, peer = bus
    pub.poll(0.503)  # attitude goes once a second: nothing due between the slots by itself
    assert peer.recv(0.0) is None
    got = ask(pub, peer, 127257, SA)
    att = [f for f in got if f.pgn == 127257]
    assert len(att) == 1 and not [f for f in got if f.pgn == 59392]
    assert n2k.decode_fix(att[0].arbitration_id, att[0].data).values["yaw"] == pytest.approx(1.0, abs=1e-4)


def _pgn_lists(tmp_path, extra: str = "", alerts: bool = False):
    """The 126464 answers (transmit, receive) of a publisher built from a config with ``extra``
    (and ``[output.nmea2000] alerts = true`` with the daemon's alert monitor attached)."""
    from gyroservice.config import load_config
    from gyroservice.daemon.alerts import AlertMonitor
    from gyroservice.output.publisher import publisher_from_config
    from tests.helpers.harness import write_config

    channel = f"mgmt-{uuid.uuid4().hex[:8]}"
    path = write_config(
        tmp_path,
        driver="fog100",
        url="/dev/null",
        rate_hz=100.0,
        channel=channel,
        duration_s=30.0,
        extra=extra,
    )
    if alerts:
        path.write_text(
            path.read_text().replace("bitrate = 250000\n", "bitrate = 250000\nalerts = true\n", 1)
        )
    cfg = load_config(path)
    pub = publisher_from_config(cfg)
    AlertMonitor().attach(cfg, {"nmea2000": pub})
    peer = can.Bus(interface="virtual", channel=channel)
    try:
        t = 0.0
        while t < 0.5:
            pub.poll(t)
            t += 0.01
        while peer.recv(0.0) is not None:
            pass
        return decode_all(f for f in ask(pub, peer, 126464, pub.claimer.address) if f.pgn == 126464)
    finally:
        pub.close()
        peer.shutdown()


@pytest.mark.parametrize("aiding", [True, False])
def test_the_receive_list_names_the_aiding_pgns_when_aiding_reads_this_bus(tmp_path, aiding):
    """126464 Receive: with [aiding.nmea2000] enabled the aiding reader takes 129026,
    129025, 129029 and 128259 from the output's bus, and the list says so (as well as the
    publisher's own 59904 and 60928); without it, only those two."""
    msgs = _pgn_lists(tmp_path, "[aiding.nmea2000]\nenabled = true\n" if aiding else "")
    assert [fields(m)["functionCode"] for m in msgs] == ["Transmit PGN list", "Receive PGN list"]
    rx = [x["pgn"].value for x in fields(msgs[1])["##list##"]]
    assert rx == sorted([59904, 60928] + ([128259, 129025, 129026, 129029] if aiding else []))


@pytest.mark.parametrize("alerts", [True, False])
def test_the_transmit_list_names_the_alert_pgns_when_they_go_out(tmp_path, alerts):
    """126464 Transmit lists 126983 Alert and 126985 Alert Text exactly when ``[output.nmea2000]
    alerts = true`` makes the publisher send them."""
    msgs = _pgn_lists(tmp_path, alerts=alerts)
    tx = {x["pgn"].value for x in fields(msgs[0])["##list##"]}
    assert ({126983, 126985} <= tx) is alerts and not ({126983, 126985} & tx and not alerts)

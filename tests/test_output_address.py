"""Address claim state machine with a fake clock."""

from __future__ import annotations

import pytest

from gyroservice.output.address import AddressClaimer, ClaimState
from gyroservice.wire import nmea2000 as n2k


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


OURS = n2k.IsoName(unique_number=5000)
LOWER = n2k.IsoName(unique_number=10)  # numerically lower NAME → wins
HIGHER = n2k.IsoName(unique_number=90000)
# bit 63 (arbitrary address capable) is the NAME's MSB: a non-capable NAME beats any capable one
LOWEST_FIXED = n2k.IsoName(unique_number=10, arbitrary_address_capable=False)


def make(preferred=35, name=OURS):
    clock = FakeClock()
    return AddressClaimer(name, preferred, clock=clock), clock


def claim_from(name, address):
    return tuple(n2k.encode_address_claim(name, address))


def test_uncontested_claim_after_250ms():
    c, clock = make()
    frames = c.start()
    assert [f.pgn for f in frames] == [60928]
    assert frames[0].source == 35 and frames[0].data == OURS.to_bytes()
    assert frames[0].header.destination == 255
    assert c.state is ClaimState.CLAIMING and not c.can_send
    clock.t += 0.249
    c.poll()
    assert not c.can_send
    clock.t += 0.002
    c.poll()
    assert c.state is ClaimState.CLAIMED and c.can_send and c.address == 35


def test_explicit_now_overrides_clock():
    c, _ = make()
    c.start(now_s=0.0)
    c.poll(now_s=0.3)
    assert c.can_send


def test_we_win_and_reassert():
    c, clock = make()
    c.start()
    clock.t += 0.1
    out = c.on_frame(*claim_from(HIGHER, 35))
    assert len(out) == 1 and out[0].source == 35 and out[0].data == OURS.to_bytes()
    clock.t += 0.2
    c.poll()
    assert c.state is ClaimState.CLAIMED and c.address == 35


def test_lose_and_move_to_next_free_address():
    c, clock = make()
    # addresses 36 and 37 are already in use by others (one via claim, one via traffic)
    c.on_frame(*claim_from(n2k.IsoName(unique_number=1), 36))
    c.on_frame(*n2k.encode_vessel_heading(0, 1.0, 37))
    c.start()
    clock.t += 0.3
    c.poll()
    assert c.can_send
    out = c.on_frame(*claim_from(LOWER, 35))
    assert c.state is ClaimState.CLAIMING and not c.can_send
    assert c.address == 38
    assert len(out) == 1 and out[0].source == 38 and out[0].pgn == 60928
    clock.t += 0.26
    c.poll()
    assert c.can_send and c.address == 38
    assert c.seen[35] == LOWER


def test_lose_wraps_around_address_space():
    c, _clock = make(preferred=253)
    c.start()
    c.on_frame(*claim_from(LOWER, 253))
    assert c.address == 0


def test_not_arbitrary_capable_cannot_claim():
    name = n2k.IsoName(unique_number=5000, arbitrary_address_capable=False)
    c, clock = make(name=name)
    c.start()
    assert c.on_frame(*claim_from(LOWER, 35))[0].source == 35  # capable NAME loses to us
    out = c.on_frame(*claim_from(LOWEST_FIXED, 35))
    assert c.state is ClaimState.CANNOT_CLAIM and not c.can_send
    assert c.address == 254
    assert len(out) == 1 and out[0].source == 254 and out[0].data == name.to_bytes()
    clock.t += 10
    c.poll()
    assert not c.can_send


def test_cannot_claim_when_every_address_taken():
    c, _clock = make()
    for addr in range(254):
        if addr != 35:
            c.on_frame(*claim_from(n2k.IsoName(unique_number=addr + 1), addr))
    c.start()
    c.on_frame(*claim_from(LOWER, 35))
    assert c.state is ClaimState.CANNOT_CLAIM and c.address == 254


def test_claims_for_other_addresses_do_not_disturb():
    c, clock = make()
    c.start()
    assert c.on_frame(*claim_from(LOWER, 40)) == []
    clock.t += 0.3
    c.poll()
    assert c.can_send and c.address == 35 and 40 in c.seen


def test_own_echo_ignored():
    c, _clock = make()
    c.start()
    assert c.on_frame(*claim_from(OURS, 35)) == []
    assert c.state is ClaimState.CLAIMING and c.address == 35


@pytest.mark.parametrize("dest", [255, 35])
def test_answers_iso_request_for_address_claim(dest):
    c, clock = make()
    c.start()
    clock.t += 0.3
    c.poll()
    out = c.on_frame(*n2k.encode_iso_request(60928, source=0x50, destination=dest))
    assert len(out) == 1 and out[0].pgn == 60928 and out[0].source == 35


def test_ignores_requests_for_others_or_other_pgns():
    c, _clock = make()
    c.start()
    assert c.on_frame(*n2k.encode_iso_request(60928, source=0x50, destination=0x51)) == []
    assert c.on_frame(*n2k.encode_iso_request(126996, source=0x50)) == []


def test_cannot_claim_answers_request_from_null_address():
    name = n2k.IsoName(unique_number=5000, arbitrary_address_capable=False)
    c, _ = make(name=name)
    c.start()
    c.on_frame(*claim_from(LOWEST_FIXED, 35))
    out = c.on_frame(*n2k.encode_iso_request(60928, source=0x50))
    assert len(out) == 1 and out[0].source == 254


def test_restart_reclaims_preferred():
    c, _clock = make()
    c.start()
    c.on_frame(*claim_from(LOWER, 35))
    assert c.address != 35
    out = c.start()
    assert c.address == 35 and out[0].source == 35 and c.state is ClaimState.CLAIMING


def test_invalid_preferred_address():
    with pytest.raises(ValueError):
        AddressClaimer(OURS, 254)

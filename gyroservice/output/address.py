"""NMEA 2000 / ISO 11783-5 address claim state machine (pure logic, injected clock).

Usage: ``frames = claimer.start()``; feed every received frame to ``on_frame()``; call
``poll()`` periodically; send whatever frames these return. Data may be sent only while
``claimer.can_send`` is True.

Rules implemented:
* claim the preferred address at start; it is ours once 250 ms pass uncontested;
* a received 60928 claim for our address: the lower NAME wins. The winner re-sends its
  claim; the loser, if arbitrary-address-capable, claims the next free address (addresses
  seen on the bus are skipped), otherwise it sends "cannot claim" (source 254) and stops;
* an ISO Request (59904) for 60928, global or to us, is answered with our claim (from
  254 when we could not claim).
"""

from __future__ import annotations

import enum
import time
from collections.abc import Callable

from ..wire import nmea2000 as n2k
from ..wire.nmea2000 import CanFrame, IsoName

CLAIM_SETTLE_S = 0.25


class ClaimState(enum.Enum):
    IDLE = "idle"
    CLAIMING = "claiming"
    CLAIMED = "claimed"
    CANNOT_CLAIM = "cannot_claim"


class AddressClaimer:
    """Tracks our source address. All methods return the frames the caller must send."""

    def __init__(
        self,
        name: IsoName,
        preferred_address: int,
        clock: Callable[[], float] = time.monotonic,
        *,
        settle_s: float = CLAIM_SETTLE_S,
        priority: int = n2k.PRIORITY_ISO,
    ) -> None:
        if not 0 <= preferred_address <= n2k.ADDRESS_MAX_USABLE:
            raise ValueError(f"preferred address {preferred_address} not in 0..253")
        self.name = name
        self.preferred_address = preferred_address
        self._clock = clock
        self._settle_s = settle_s
        self._priority = priority
        self._address = preferred_address
        self._state = ClaimState.IDLE
        self._claim_started_s = 0.0
        #: address -> NAME (or None if only seen as a source of other traffic)
        self.seen: dict[int, IsoName | None] = {}

    # -- properties ----------------------------------------------------------------------
    @property
    def state(self) -> ClaimState:
        return self._state

    @property
    def address(self) -> int:
        """Our current (or attempted) source address; 254 when we cannot claim."""
        return n2k.ADDRESS_NULL if self._state is ClaimState.CANNOT_CLAIM else self._address

    @property
    def can_send(self) -> bool:
        return self._state is ClaimState.CLAIMED

    def settle_until_s(self) -> float:
        """When a claim under way becomes ours if uncontested (meaningful while CLAIMING)."""
        return self._claim_started_s + self._settle_s

    # -- inputs --------------------------------------------------------------------------
    def _now(self, now_s: float | None) -> float:
        return self._clock() if now_s is None else now_s

    def claim_frame(self) -> CanFrame:
        return n2k.encode_address_claim(self.name, self.address, priority=self._priority)

    def start(self, now_s: float | None = None) -> list[CanFrame]:
        """(Re)start claiming the preferred address."""
        self._address = self.preferred_address
        return self._begin_claim(self._now(now_s))

    def poll(self, now_s: float | None = None) -> list[CanFrame]:
        """Advance timers: CLAIMING becomes CLAIMED after 250 ms uncontested."""
        if self._state is ClaimState.CLAIMING and self._now(now_s) - self._claim_started_s >= self._settle_s:
            self._state = ClaimState.CLAIMED
        return []

    def on_frame(self, arbitration_id: int, data: bytes, now_s: float | None = None) -> list[CanFrame]:
        """Handle a received frame (any PGN); returns frames to send in response."""
        now = self._now(now_s)
        claim = n2k.decode_address_claim(arbitration_id, data)
        if claim is not None:
            return self._on_claim(*claim, now)
        source = arbitration_id & 0xFF
        if source <= n2k.ADDRESS_MAX_USABLE and source != self._address:
            self.seen.setdefault(source, None)
        request = n2k.decode_iso_request(arbitration_id, data)
        if (
            request is not None
            and request.requested_pgn == n2k.PGN_ISO_ADDRESS_CLAIM
            and (
                request.destination in (n2k.ADDRESS_GLOBAL, self.address)
                and self._state is not ClaimState.IDLE
            )
        ):
            return [self.claim_frame()]
        return []

    # -- internals -----------------------------------------------------------------------
    def _begin_claim(self, now: float) -> list[CanFrame]:
        self._state = ClaimState.CLAIMING
        self._claim_started_s = now
        return [self.claim_frame()]

    def _on_claim(self, source: int, their_name: IsoName, now: float) -> list[CanFrame]:
        if source > n2k.ADDRESS_MAX_USABLE:
            return []  # someone else's "cannot claim"
        if their_name.to_int() == self.name.to_int():
            return []  # our own claim echoed back
        self.seen[source] = their_name
        active = self._state in (ClaimState.CLAIMING, ClaimState.CLAIMED)
        if not active or source != self._address:
            return []
        if self.name.to_int() < their_name.to_int():
            return [self.claim_frame()]  # we win: re-assert
        return self._lose(now)

    def _lose(self, now: float) -> list[CanFrame]:
        if self.name.arbitrary_address_capable:
            free = self._next_free_address(self._address)
            if free is not None:
                self._address = free
                return self._begin_claim(now)
        self._state = ClaimState.CANNOT_CLAIM
        return [self.claim_frame()]

    def _next_free_address(self, start: int) -> int | None:
        span = n2k.ADDRESS_MAX_USABLE + 1
        for step in range(1, span):
            candidate = (start + step) % span
            if candidate not in self.seen:
                return candidate
        return None

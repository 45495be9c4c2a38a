"""What the daemon needs of an output: the :class:`Output` protocol.

The daemon keeps a list of outputs (built by :func:`gyroservice.output.registry.build_outputs`
from the ``[output.*]`` tables) and treats them alike: every new solution goes to
:meth:`Output.update` with its one integrity verdict, the poll task calls :meth:`Output.poll`
and sleeps until the earliest :meth:`Output.next_due_s`, an output :attr:`Output.in_failure`
is reopened with the input's backoff, and all are closed at shutdown or reload.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from ..integrity import Integrity
from ..snapshot import Snapshot


@runtime_checkable
class Output(Protocol):
    """One heading output. ``label`` is what the log calls it ("NMEA 2000 on can0").

    Times are the daemon's monotonic seconds (``now_s``). I/O errors are the output's to
    count and log; :meth:`poll` raises only on a bug."""

    label: str

    def update(self, snapshot: Snapshot, integrity: Integrity) -> None:
        """Store the latest solution and its verdict (sent when due: the heading only
        while ``integrity.heading_out``)."""

    def poll(self, now_s: float) -> int:
        """Send what is due; returns how much was sent (frames, bytes)."""

    def next_due_s(self) -> float | None:
        """When the next send is due (None: poll again at once)."""

    @property
    def in_failure(self) -> bool:
        """Whether the last send failed or the port is not open (time to reopen)."""

    def reopen(self) -> bool:
        """Recreate the port; True when it opened."""

    def close(self) -> None:
        """Release the port (idempotent)."""

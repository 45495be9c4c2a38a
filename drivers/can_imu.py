"""IMU samples on CAN, laid out by a DBC file (decoded with cantools).

A sample is split over several CAN messages that all carry the same sample
counter signal; the driver pairs them by counter and emits the sample when every
message of the group has arrived. Time is ``unwrapped counter / rate_hz``.

Default DBC (package data ``gyroservice/data/can-imu.dbc``; ``config/can-imu.dbc`` in the
checkout): three classic 8-byte frames per sample,
standard IDs 0x310 ``IMU_X``, 0x311 ``IMU_Y``, 0x312 ``IMU_Z``, each with
``Counter`` (u8), ``Gyro<axis>`` (int32, 1e-9 rad/s, +-2.147 rad/s) and
``Accel<axis>`` (int24, 1e-5 m/s^2, +-83.9 m/s^2 = +-8.55 g). Three gyro values at
32 bits do not fit one classic frame, and 1e-9 rad/s resolution needs 32 bits.

Accounting is per CAN frame: ``frames_ok`` counts frames that went into an emitted
sample; each dropped frame counts once under a reject reason.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

import can
import cantools
import numpy as np
from pydantic import Field, ValidationInfo, field_validator, model_validator

from gyroservice.drivers import CanDriver, DriverOptions, checking_files, config_path
from gyroservice.ranges import _short  # the config errors' way of quoting
from gyroservice.resources import data_path
from gyroservice.safe_io import MIB, UnsafeFileError, read_capped
from gyroservice.samples import ImuBlock

from .checks import G0, MAX_ACCEL_MPS2, MAX_GYRO_RAD_S, WrapClock, never_raise
from .framed import counter_of

DEFAULT_DBC = data_path("can-imu.dbc")  # package data; config/can-imu.dbc in the checkout links to it
MAX_PENDING = 4  # incomplete sample groups kept while waiting for their other frames


#: one frame's signals by name (raw numbers scaled: no choice names)
SignalValues = dict[str, float]
#: a frame's route: (message name, decode function, signals to range-check with their limits)
_Route = tuple[str, Callable[[bytes], SignalValues], list[tuple[str, float]]]


def _fast_decoder(m: cantools.database.can.Message) -> Callable[[bytes], SignalValues] | None:
    """A plain-Python decoder for messages of little-endian integer signals, else None.

    cantools' generic decode costs ~5x more per frame; at 1 kHz x 3 frames that is
    the driver's whole CPU budget. Anything else (big-endian, float, multiplexed)
    goes through cantools.
    """
    if m.is_multiplexed() or any(s.byte_order != "little_endian" or s.is_float for s in m.signals):
        return None
    spec = [
        (
            s.name,
            s.start,
            (1 << s.length) - 1,
            s.is_signed,
            1 << (s.length - 1),
            1 << s.length,
            s.scale,
            s.offset,
        )
        for s in m.signals
    ]
    length = m.length

    def decode(data: bytes) -> SignalValues:
        if len(data) < length:
            raise ValueError("short frame")
        raw = int.from_bytes(data[:length], "little")
        out: SignalValues = {}
        for name, start, mask, signed, half, full, scale, offset in spec:
            v = (raw >> start) & mask
            if signed and v >= half:
                v -= full
            out[name] = v * scale + offset
        return out

    return decode


def _bad_value(vals: SignalValues, checked: list[tuple[str, float]]) -> str | None:
    for name, limit in checked:
        v = float(vals[name])
        if not math.isfinite(v):
            return "nonfinite"
        if abs(v) > limit:
            return "out_of_range"
    return None


#: Largest DBC file read: a whole vehicle's DBC is a few hundred kB.
MAX_DBC_BYTES = 8 * MIB


class CanImuOptions(DriverOptions):
    """``[input.can-imu]`` (see :class:`CanImuDriver`)."""

    dbc: str | None = None
    counter_signal: str | None = None
    gyro_signals: list[str] | None = None
    accel_signals: list[str] | None = None
    messages: list[str] | None = Field(default=None, max_length=64)

    @field_validator("dbc")
    @classmethod
    def _dbc(cls, v: str | None, info: ValidationInfo) -> str | None:
        return config_path(v, info)

    @model_validator(mode="after")
    def _dbc_describes_the_imu(self, info: ValidationInfo) -> CanImuOptions:
        """The DBC is a regular file under MAX_DBC_BYTES that cantools parses, and the
        driver finds its counter, gyro and accelerometer signals in it (the driver itself
        is built from these options, so config and driver cannot differ)."""
        if self.dbc is None or not checking_files(info):
            return self
        try:
            text = read_capped(self.dbc, MAX_DBC_BYTES).decode("cp1252")  # cantools' DBC encoding
            cantools.database.load_string(text, database_format="dbc")
        except UnsafeFileError as e:
            raise ValueError(f"dbc: {e}") from None
        except Exception as e:  # cantools raises many types on bad input
            raise ValueError(
                f"dbc: {self.dbc}: not a DBC file cantools can read "
                f"({type(e).__name__}: {_short(str(e), 200)})"
            ) from None
        try:
            CanImuDriver(100.0, self.driver_dict())
        except Exception as e:  # any refusal of the driver names the DBC
            raise ValueError(
                f"dbc: {self.dbc}: does not hold the IMU messages the can-imu driver "
                f"needs: {type(e).__name__}: {_short(str(e), 200)}"
            ) from None
        return self

    @field_validator("gyro_signals", "accel_signals")
    @classmethod
    def _three(cls, v: list[str] | None) -> list[str] | None:
        if v is not None and len(v) != 3:
            raise ValueError(f"must name 3 signals, x y z (got {len(v)})")
        return v


class CanImuDriver(CanDriver):
    """CAN IMU decoder/encoder.

    Options (``[input.can-imu]``):

    - ``dbc``: path of the DBC file (default: the shipped :data:`DEFAULT_DBC`)
    - ``counter_signal``: name of the sample counter signal (``"Counter"``), present in
      every IMU message
    - ``gyro_signals``: 3 signal names, x y z FRD, rad/s (``GyroX``, ``GyroY``, ``GyroZ``)
    - ``accel_signals``: 3 signal names, m/s^2 (``AccelX``, ``AccelY``, ``AccelZ``)
    - ``messages``: message names forming one sample (default: every message of the
      DBC that has the counter signal)
    - ``max_gyro_rad_s`` (50), ``max_accel_g`` (50)

    Reject reasons: ``undecodable`` (cantools cannot decode, e.g. short DLC),
    ``nonfinite``, ``out_of_range`` (a signal of that frame), ``unpaired`` (the other
    frames of its sample never came), ``duplicate`` (sample counter repeated).
    Frames with IDs not in the DBC, error and remote frames are ignored and
    counted in ``stats.flags["foreign_id"]``.
    """

    name = "can-imu"
    Options = CanImuOptions

    def __init__(self, rate_hz: float, options: dict[str, Any] | None = None) -> None:
        super().__init__(rate_hz, options)
        if not (self.rate_hz > 0 and np.isfinite(self.rate_hz)):
            raise ValueError("rate_hz must be positive")
        o = self.options
        self.dbc_path = Path(o.get("dbc", DEFAULT_DBC)).expanduser()
        # a DBC file: a CAN database
        self.db = cast("cantools.database.can.Database", cantools.database.load_file(str(self.dbc_path)))
        self.counter_signal = str(o.get("counter_signal", "Counter"))
        self.gyro_signals = list(o.get("gyro_signals", ["GyroX", "GyroY", "GyroZ"]))
        self.accel_signals = list(o.get("accel_signals", ["AccelX", "AccelY", "AccelZ"]))
        if len(self.gyro_signals) != 3 or len(self.accel_signals) != 3:
            raise ValueError("gyro_signals and accel_signals need 3 names each")
        names = o.get("messages")
        if names is None:
            msgs = [m for m in self.db.messages if any(s.name == self.counter_signal for s in m.signals)]
        else:
            msgs = [self.db.get_message_by_name(n) for n in names]
        if not msgs:
            raise ValueError(f"no message in {self.dbc_path} has signal {self.counter_signal!r}")
        self.messages = msgs
        where: dict[str, Any] = {}
        for m in msgs:
            sig = {s.name: s for s in m.signals}
            if self.counter_signal not in sig:
                raise ValueError(f"message {m.name} lacks the counter signal {self.counter_signal!r}")
            for s in self.gyro_signals + self.accel_signals:
                if s in sig:
                    where[s] = m
        missing = [s for s in self.gyro_signals + self.accel_signals if s not in where]
        if missing:
            raise ValueError(f"signals not found in the IMU messages: {missing}")
        self._where = where
        self._by_key = {(m.frame_id, bool(m.is_extended_frame)): m for m in msgs}
        self._decoders: dict[str, Callable[[bytes], SignalValues]] = {
            m.name: _fast_decoder(m)
            or cast("Callable[[bytes], SignalValues]", lambda data, m=m: m.decode(data, decode_choices=False))
            for m in msgs
        }
        self._limits = {s: float(o.get("max_gyro_rad_s", MAX_GYRO_RAD_S)) for s in self.gyro_signals}
        amax = float(o.get("max_accel_g", MAX_ACCEL_MPS2 / G0)) * G0
        self._limits.update({s: amax for s in self.accel_signals})
        checked = {
            m.name: [(s.name, self._limits[s.name]) for s in m.signals if s.name in self._limits]
            for m in msgs
        }
        # (frame id, extended) -> (message name, decode function, signals to range-check)
        # (the id of a frame that is not a CAN data frame may be None: no route)
        self._route: dict[tuple[int | None, bool], _Route] = {
            k: (m.name, self._decoders[m.name], checked[m.name]) for k, m in self._by_key.items()
        }
        bits = {m.get_signal_by_name(self.counter_signal).length for m in msgs}
        if len(bits) != 1:
            raise ValueError("the counter signal must have the same length in every message")
        self.counter_bits = bits.pop()
        self._clock = WrapClock(self.counter_bits)
        self._pending: dict[int, dict[str, SignalValues]] = {}

    def reset(self) -> None:
        self._pending.clear()
        self._clock.reset()

    def can_filters(self) -> list[dict[str, int | bool]]:
        """One exact-ID filter per IMU message of the DBC."""
        return [
            {
                "can_id": m.frame_id,
                "can_mask": 0x1FFFFFFF if m.is_extended_frame else 0x7FF,
                "extended": bool(m.is_extended_frame),
            }
            for m in self.messages
        ]

    def _abandon(self, counter: int) -> None:
        self.stats.rejects["unpaired"] += len(self._pending.pop(counter))

    @never_raise
    def feed_can(self, messages: list[can.Message]) -> ImuBlock:
        st, nparts = self.stats, len(self.messages)
        done: list[tuple[int, dict[str, SignalValues]]] = []
        for msg in messages:
            if getattr(msg, "is_error_frame", False) or getattr(msg, "is_remote_frame", False):
                st.flags["foreign_id"] += 1
                continue
            route = self._route.get(
                (getattr(msg, "arbitration_id", None), bool(getattr(msg, "is_extended_id", False)))
            )
            if route is None:
                st.flags["foreign_id"] += 1
                continue
            name, decode, checked = route
            try:
                vals = decode(bytes(msg.data))
                c = int(vals[self.counter_signal])
            except Exception:  # cantools raises several types on bad data
                st.rejects["undecodable"] += 1
                continue
            reason = _bad_value(vals, checked)
            if reason:
                st.rejects[reason] += 1
                continue
            group = self._pending.get(c)
            if group is not None and name in group:  # counter wrapped onto a stale group
                self._abandon(c)
                group = None
            if group is None:
                group = self._pending[c] = {}
            group[name] = vals
            if len(group) == nparts:
                for older in list(self._pending):  # dicts keep insertion order
                    if older == c:
                        break
                    self._abandon(older)
                done.append((c, self._pending.pop(c)))
            elif len(self._pending) > MAX_PENDING:
                self._abandon(next(iter(self._pending)))
        if not done:
            return ImuBlock.empty()
        n, step, dup, _ = self._clock.update(np.array([c for c, _ in done], dtype=np.int64))
        st.gaps += int(np.maximum(step - 1, 0).sum())
        if dup.any():
            st.rejects["duplicate"] += int(dup.sum()) * nparts
        keep = ~dup
        merged = [{k: v for g in grp.values() for k, v in g.items()} for _, grp in done]
        gyro = np.array([[s[k] for k in self.gyro_signals] for s in merged], dtype=np.float64)
        accel = np.array([[s[k] for k in self.accel_signals] for s in merged], dtype=np.float64)
        st.frames_ok += int(keep.sum()) * nparts
        return ImuBlock(n[keep] / self.rate_hz, gyro[keep], accel[keep], np.ones(int(keep.sum()), dtype=bool))

    def encode_can(self, block: ImuBlock) -> list[can.Message]:
        """CAN messages of ``block`` (message timestamps = ``t_s``); values outside a
        signal's DBC range saturate, NaN becomes 0 for integer signals."""
        counters = counter_of(block.t_s, self.rate_hz, self.counter_bits).tolist()
        cols = dict(zip(self.gyro_signals, block.gyro_rad_s.T, strict=False))
        cols.update(zip(self.accel_signals, block.accel_mps2.T, strict=False))
        out = []
        plan = []
        for m in self.messages:
            sigs = []
            for s in m.signals:
                if s.name in cols:
                    x = np.asarray(cols[s.name], dtype=np.float64)
                    if not s.is_float:
                        x = np.nan_to_num(x, nan=0.0)
                        lo = s.minimum if s.minimum is not None else -np.inf
                        hi = s.maximum if s.maximum is not None else np.inf
                        x = np.clip(x, lo, hi)
                    sigs.append((s.name, x.tolist()))
            base = {s.name: 0 for s in m.signals if s.name not in cols}
            plan.append((m, base, sigs))
        ts = block.t_s.tolist()
        for i, c in enumerate(counters):
            for m, base, sigs in plan:
                values = dict(base)
                values[self.counter_signal] = c
                values.update({name: x[i] for name, x in sigs})
                data = m.encode(values, strict=False)
                out.append(
                    can.Message(
                        timestamp=ts[i],
                        arbitration_id=m.frame_id,
                        is_extended_id=bool(m.is_extended_frame),
                        data=data,
                        is_fd=bool(getattr(m, "is_fd", False)) or len(data) > 8,
                    )
                )
        return out

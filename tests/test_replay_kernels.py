"""The replay's fast kernels against plain references: the lexer's clean-stream test for
headers of every width (integer fields or bytes), the counter clock, the mechanisation's blocked
quaternion scan, its rotation-vector series and its history ring."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gyroservice.nav.mechanisation import History, _prefix_product, _rotvec_quat
from gyroservice.quat import quat_from_rotvec, quat_left, quat_mul
from gyroservice_drivers import crc as crc_module
from gyroservice_drivers.checks import WrapClock
from gyroservice_drivers.crc import CRC16_CCITT_FALSE, CRC32_MPEG2
from gyroservice_drivers.lexer import FrameLexer, python_scan

#: (header, frame length, CRC): a 2- and a 4-byte header take the integer-field test, 3 bytes the bytes
LEXERS = [
    (b"\xab\xcd", 10, CRC16_CCITT_FALSE),
    (b"\xab\xcd\xef", 11, CRC16_CCITT_FALSE),
    (b"\xfe\x81\xff\x55", 14, CRC32_MPEG2),
]


def frame(header: bytes, length: int, crc, body: bytes) -> bytes:
    head = header + body[: length - len(header) - crc.nbytes]
    return head + crc.calc(head).to_bytes(crc.nbytes, "big")


@pytest.mark.parametrize(("header", "length", "crc"), LEXERS)
@settings(max_examples=150, deadline=None)
@given(
    prefix=st.binary(max_size=12),
    bodies=st.lists(st.binary(min_size=12, max_size=12), min_size=2, max_size=30),
    tail=st.binary(max_size=20),
    dup=st.integers(0, 40),
    flip=st.integers(-1, 400),
)
def test_clean_stream_test_equals_the_walk(header, length, crc, prefix, bodies, tail, dup, flip):
    """The one-reshape path gives what the byte walk gives, or stands aside: for identical
    neighbours, a bad CRC, a broken header, whatever the header's width."""
    frames = [frame(header, length, crc, b) for b in bodies]
    if dup < len(frames):
        frames.insert(dup, frames[dup])
    buf = bytearray(prefix + b"".join(frames) + tail)
    if 0 <= flip < len(buf):
        buf[flip] ^= 0x10
    buf = bytes(buf)
    lex = FrameLexer(header, length, crc)
    assert (lex._words is not None) == (len(header) != 3)
    saved, crc_module._VECTOR_MIN_ROWS = crc_module._VECTOR_MIN_ROWS, 0  # force the numpy CRC
    try:
        fast = lex._scan_back_to_back(buf, np.frombuffer(buf, dtype=np.uint8))
        frames_v, bad, keep_from = lex._scan_vectorised(buf)
    finally:
        crc_module._VECTOR_MIN_ROWS = saved
    ref_frames, ref_bad, ref_keep = python_scan(buf, header, length, crc.calc, crc.nbytes)
    assert [bytes(f) for f in frames_v] == ref_frames and (bad, keep_from) == (ref_bad, ref_keep)
    clean = flip < 0 or flip >= len(buf)
    distinct = all(a[-crc.nbytes :] != b[-crc.nbytes :] for a, b in itertools.pairwise(frames))
    starts_at_prefix = buf.find(header) == len(prefix)
    if clean and starts_at_prefix and distinct and len(tail) < length and not tail.count(header):
        assert fast is not None  # the common case really takes the fast path
    if clean and not distinct and starts_at_prefix:
        assert fast is None  # identical neighbours: the walk's repeat rule decides
    if fast is not None:
        assert [bytes(f) for f in fast[0]] == ref_frames and fast[1:] == (ref_bad, ref_keep)


def reference_clock(bits: int, backwards: bool, chunks: list[np.ndarray]) -> list[tuple[np.ndarray, ...]]:
    """WrapClock's arithmetic as first written (concatenate, %, where): the reference."""
    mod, last, value, out = 1 << bits, None, 0, []
    for raw in chunks:
        first = last is None
        if last is None:
            last, value = int(raw[0]), int(raw[0])
        prev = np.concatenate((np.array([last], dtype=np.int64), raw[:-1]))
        step = (raw - prev) % mod
        dup = step == 0
        back = step >= mod // 2 if backwards else np.zeros(raw.shape, dtype=bool)
        if first:
            dup[0] = False
        step_eff = np.where(dup | back, 0, step)
        unwrapped = value + np.cumsum(step_eff)
        last, value = int(raw[-1]), int(unwrapped[-1])
        out.append((unwrapped, step_eff, dup, back))
    return out


@pytest.mark.parametrize(("bits", "backwards"), [(7, False), (16, False), (32, True)])
@settings(max_examples=100, deadline=None)
@given(data=st.data())
def test_wrap_clock_equals_reference(bits, backwards, data):
    """Steps forward, repeats, wraps and (for timestamps) steps back, chunked anyhow."""
    n_chunks = data.draw(st.integers(1, 5))
    values = st.lists(st.integers(0, (1 << bits) - 1), min_size=1, max_size=40)
    chunks = [np.array(data.draw(values), dtype=np.int64) for _ in range(n_chunks)]
    clock = WrapClock(bits, backwards=backwards)
    want_all = reference_clock(bits, backwards, chunks)
    for got, want in zip((clock.update(c) for c in chunks), want_all, strict=True):
        for g, w in zip(got, want, strict=True):
            assert g.dtype == w.dtype and np.array_equal(g, w)


@pytest.mark.parametrize("n", [1, 2, 3, 10, 101, 1001])
def test_blocked_prefix_product_is_the_chain(n):
    """Every prefix of n left-multiplication matrices is the quaternion chain q0 q1 ... qk."""
    rng = np.random.default_rng(n)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    want = [q[0]]
    for k in range(1, n):
        want.append(quat_mul(want[-1], q[k]))
    got = _prefix_product(quat_left(q))
    assert got.shape == (n, 4, 4)
    np.testing.assert_allclose(got[:, :, 0], np.array(want), rtol=0, atol=1e-13)
    np.testing.assert_allclose(got, quat_left(np.array(want)), rtol=0, atol=1e-13)


@pytest.mark.parametrize("scale", [1e-7, 9.9e-5, 1e-3, 0.5])
def test_rotvec_series_is_the_library_to_the_bit(scale):
    """Below the series limit on every row and above it on some: quat_from_rotvec's numbers."""
    phi = np.random.default_rng(7).uniform(-scale, scale, size=(200, 3)) / np.sqrt(3.0)
    assert np.array_equal(_rotvec_quat(phi), quat_from_rotvec(phi))


@settings(max_examples=100, deadline=None)
@given(size=st.integers(2, 9), adds=st.lists(st.integers(1, 25), min_size=1, max_size=8))
def test_history_ring_keeps_the_last_epochs(size, adds):
    """After any sequence of adds (longer than the ring too) the ring holds the last ``size``
    epochs at the positions a modular index gives."""
    h = History(size)
    t_all: list[float] = []
    nxt = 0
    for n in adds:
        t = np.arange(len(t_all), len(t_all) + n, dtype=float)
        v, pos = np.column_stack([t, -t, 2 * t]), np.column_stack([3 * t, t, -t])
        h.add(t, v, pos)
        t_all += t.tolist()
        nxt = (nxt + min(n, size)) % size
        assert h._next == nxt
    last = np.array(t_all[-size:])
    order = np.argsort(h.t_s)
    kept = h.t_s[order][np.isfinite(h.t_s[order])]
    assert np.array_equal(kept, last)
    assert np.array_equal(h.v_ned_mps[order][-len(last) :], np.column_stack([last, -last, 2 * last]))
    assert np.array_equal(h.pos[order][-len(last) :], np.column_stack([3 * last, last, -last]))

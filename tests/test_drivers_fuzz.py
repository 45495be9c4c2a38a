"""Property tests of every driver against hostile input (hypothesis).

Properties: nothing escapes ``feed``/``feed_can``; every valid frame embedded in
garbage comes out; every byte is accounted for (accepted frames, skipped bytes,
pending tail); rejects add up to the well-delimited frames fed; bit flips die by CRC.
"""

from __future__ import annotations

import itertools
import math

import can
import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import gyroservice_drivers.crc as crc_module
from gyroservice.samples import ImuBlock
from gyroservice_drivers.can_imu import CanImuDriver
from gyroservice_drivers.crc import CRC16_CCITT_FALSE
from gyroservice_drivers.csv_driver import CsvDriver
from gyroservice_drivers.fog100 import Fog100Driver
from gyroservice_drivers.kvh1750 import Kvh1750Driver
from gyroservice_drivers.lexer import FrameLexer, python_scan

FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])

STREAM = {
    "kvh-A": lambda: Kvh1750Driver(100.0),
    "kvh-B-delta-deg": lambda: Kvh1750Driver(
        100.0, {"format": "B", "gyro_output": "delta", "gyro_unit": "deg"}
    ),
    "fog-default": lambda: Fog100Driver(100.0),
    "fog-le-float-crc32": lambda: Fog100Driver(
        100.0, {"byteorder": "little", "value_type": "float32", "crc": "crc32"}
    ),
}
CRC32_STREAM = ["kvh-A", "kvh-B-delta-deg", "fog-le-float-crc32"]  # CRC collisions: 2**-32, not 2**-16
FLOAT_STREAM = ["kvh-A", "kvh-B-delta-deg", "fog-le-float-crc32"]


def header_of(d) -> bytes:
    return d.lexer.header


def frame_len(d) -> int:
    return d.lexer.length


def frames_of(d, n: int, seed: int) -> list[bytes]:
    rng = np.random.default_rng(seed)
    blk = ImuBlock.from_arrays(np.arange(n) / d.rate_hz, rng.normal(0, 0.5, (n, 3)), rng.normal(0, 5, (n, 3)))
    raw = type(d)(d.rate_hz, d.options).encode(blk)
    L = frame_len(d)
    return [raw[i : i + L] for i in range(0, len(raw), L)]


def make(name: str, vectorised: bool):
    """A driver; ``vectorised`` forces the numpy walk even for tiny buffers."""
    d = STREAM[name]()
    if vectorised:
        d.lexer._small = 0
    return d


def feed_split(d, data: bytes, cuts: list[int]) -> ImuBlock:
    pos = sorted({min(c, len(data)) for c in cuts} | {0, len(data)})
    return ImuBlock.concat([d.feed(data[a:b]) for a, b in itertools.pairwise(pos)])


def assert_bytes_accounted(d, total: int) -> None:
    st_ = d.stats
    taken = st_.frames_ok + st_.frames_rejected - st_.rejects["crc"]  # CRC-valid frames consumed whole
    assert taken * frame_len(d) + st_.bytes_skipped + d.lexer.pending == total
    assert not st_.flags["internal_error"]


cuts_st = st.lists(st.integers(0, 5000), max_size=12)


@FUZZ
@given(vec=st.booleans(), name=st.sampled_from(sorted(STREAM)), data=st.binary(max_size=3000), cuts=cuts_st)
def test_random_bytes_never_raise(vec, name, data, cuts):
    d = make(name, vec)
    blk = feed_split(d, data, cuts)
    assert np.isfinite(blk.gyro_rad_s).all() and np.isfinite(blk.accel_mps2).all()
    assert_bytes_accounted(d, len(data))


@FUZZ
@given(
    vec=st.booleans(),
    name=st.sampled_from(sorted(STREAM)),
    n=st.integers(1, 25),
    seed=st.integers(0, 2**31),
    garbage=st.lists(st.binary(max_size=80), min_size=26, max_size=26),
    cuts=cuts_st,
)
def test_frames_in_headerless_garbage_all_recovered(vec, name, n, seed, garbage, cuts):
    d = make(name, vec)
    hdr = header_of(d)
    garbage = [g for g in garbage if hdr not in g]
    assume(len(garbage) > n)
    frames = frames_of(d, n, seed)
    data = b"".join(g + f for g, f in zip(garbage, frames, strict=False)) + garbage[n]
    ref = STREAM[name]().feed(b"".join(frames))
    got = feed_split(d, data, cuts)
    assert len(got) == n and d.stats.frames_ok == n and d.stats.frames_rejected == 0
    np.testing.assert_array_equal(got.gyro_rad_s, ref.gyro_rad_s)
    np.testing.assert_array_equal(got.t_s, ref.t_s)
    assert d.stats.bytes_skipped + d.lexer.pending == sum(map(len, garbage[: n + 1]))
    assert_bytes_accounted(d, len(data))


@st.composite
def header_like(draw, hdr: bytes, frames: list[bytes]):
    """Garbage made of headers, header prefixes, truncated real frames and noise."""
    parts = draw(
        st.lists(
            st.one_of(
                st.just(hdr),
                st.integers(1, len(hdr) - 1).map(lambda k: hdr[:k]),
                st.tuples(st.integers(0, len(frames) - 1), st.integers(len(hdr), len(frames[0]) - 1)).map(
                    lambda ik: frames[ik[0]][: ik[1]]
                ),
                st.binary(min_size=1, max_size=12),
            ),
            max_size=6,
        )
    )
    return b"".join(parts)


@FUZZ
@given(
    vec=st.booleans(),
    name=st.sampled_from(CRC32_STREAM),
    n=st.integers(1, 15),
    seed=st.integers(0, 2**31),
    data=st.data(),
)
def test_frames_in_header_like_garbage_all_recovered(vec, name, n, seed, data):
    d = make(name, vec)
    frames = frames_of(d, n, seed)
    gen = header_like(header_of(d), frames)
    stream = b"".join(data.draw(gen) + f for f in frames)
    got = d.feed(stream)
    ref = STREAM[name]().feed(b"".join(frames))
    assert len(got) == n and d.stats.frames_ok == n
    # only false headers were refused, and exact repeats of a real frame (a truncated copy
    # whose missing last byte equals the next header's first byte yields to that frame:
    # test_truncated_copy_whose_crc_byte_equals_the_next_header_yields)
    repeats = sum(stream.count(f) for f in set(frames)) - n
    assert set(d.stats.rejects) <= {"crc", "duplicate"}
    assert d.stats.rejects.get("duplicate", 0) <= repeats
    np.testing.assert_array_equal(got.accel_mps2, ref.accel_mps2)
    assert_bytes_accounted(d, len(stream))


@FUZZ
@given(
    vec=st.booleans(),
    name=st.sampled_from(CRC32_STREAM),
    seed=st.integers(0, 2**31),
    ops=st.lists(st.sampled_from(["ok", "dup", "trunc", "flip"]), min_size=1, max_size=30),
    rnd=st.randoms(use_true_random=False),
    cuts=cuts_st,
)
def test_truncated_duplicated_flipped_frames_accounted(vec, name, seed, ops, rnd, cuts):
    ops = ops + ["ok"]  # a final intact frame, so every damaged candidate is complete
    d = make(name, vec)
    hdr, L = header_of(d), frame_len(d)
    frames = frames_of(d, len(ops), seed)
    out = []
    for op, f in zip(ops, frames, strict=False):
        assume(f.find(hdr, 1) < 0)
        if op == "ok":
            out.append(f)
        elif op == "dup":
            out += [f, f]
        elif op == "trunc":
            out.append(f[: rnd.randrange(len(hdr), L)])
        else:
            b = bytearray(f)
            i = rnd.randrange(len(hdr), L)
            b[i] ^= 1 << rnd.randrange(8)
            assume(bytes(b).find(hdr, 1) < 0)
            out.append(bytes(b))
    stream = b"".join(out)
    got = feed_split(d, stream, cuts)
    n_ok, n_dup = ops.count("ok"), ops.count("dup")
    n_bad = ops.count("trunc") + ops.count("flip")
    assert len(got) == d.stats.frames_ok == n_ok + n_dup
    assert d.stats.rejects["crc"] == n_bad
    assert d.stats.rejects["duplicate"] == n_dup
    assert d.stats.frames_ok + d.stats.frames_rejected == len(ops) + n_dup  # well-delimited frames fed
    first_good = min(i for i, op in enumerate(ops) if op in ("ok", "dup"))
    # losses before the first good frame are invisible to the counter
    assert d.stats.gaps == sum(op in ("trunc", "flip") for op in ops[first_good:])
    assert np.all(np.diff(got.t_s) > 0)
    assert_bytes_accounted(d, len(stream))


@FUZZ
@given(
    name=st.sampled_from(sorted(STREAM)),
    n=st.integers(1, 30),
    seed=st.integers(0, 2**31),
    flips=st.lists(st.integers(0, 10**6), min_size=1, max_size=5),
)
def test_single_bit_flips_rejected_by_crc(name, n, seed, flips):
    d = STREAM[name]()
    hdr, L = header_of(d), frame_len(d)
    frames = frames_of(d, n, seed)
    raw = bytearray(b"".join(frames))
    hit = set()
    for x in flips:
        i = x % n
        if i in hit:
            continue
        hit.add(i)
        raw[i * L + len(hdr) + (x // n) % (L - len(hdr))] ^= 1 << (x % 8)
    assume(all(bytes(raw[i * L : (i + 1) * L]).find(hdr, 1) < 0 for i in range(n)))
    got = d.feed(bytes(raw))
    assert d.stats.rejects["crc"] == len(hit) and len(got) == n - len(hit)


value_kind = st.sampled_from(["ok", "nan", "inf", "huge_gyro", "huge_accel", "overflow"])


@FUZZ
@given(
    name=st.sampled_from(FLOAT_STREAM),
    kinds=st.lists(value_kind, min_size=1, max_size=40),
    axis=st.integers(0, 2),
    sign=st.sampled_from([1.0, -1.0]),
)
def test_nonfinite_and_huge_values_never_pass(name, kinds, axis, sign):
    n = len(kinds)
    g, a = np.full((n, 3), 1e-3), np.tile([0.0, 0.0, -9.8], (n, 1))
    for i, k in enumerate(kinds):
        if k == "nan":
            g[i, axis] = math.nan
        elif k == "inf":
            a[i, axis] = sign * math.inf
        elif k == "huge_gyro":
            g[i, axis] = sign * 51.0
        elif k == "huge_accel":
            a[i, axis] = sign * 51 * 9.80665
        elif k == "overflow":
            g[i, axis] = sign * 1e39  # beyond float32: encodes as +-inf
    d = STREAM[name]()
    blk = ImuBlock.from_arrays(np.arange(n) / 100.0, g, a)
    got = d.feed(STREAM[name]().encode(blk))
    assert np.isfinite(got.gyro_rad_s).all() and np.isfinite(got.accel_mps2).all()
    assert len(got) == d.stats.frames_ok == kinds.count("ok")
    assert d.stats.rejects["nonfinite"] == kinds.count("nan") + kinds.count("inf") + kinds.count("overflow")
    assert d.stats.rejects["out_of_range"] == kinds.count("huge_gyro") + kinds.count("huge_accel")
    assert d.stats.frames_ok + d.stats.frames_rejected == n


# --- the vectorised walk against the byte-by-byte oracle -------------------------
HDR, LEN = b"\xab\xcd", 10
LEX_CRC = CRC16_CCITT_FALSE  # 16-bit and tiny frames: collisions and overlaps do happen


def small_frame(body: bytes) -> bytes:
    body = HDR + body
    return body + LEX_CRC.calc(body).to_bytes(2, "big")


piece = st.one_of(
    st.binary(min_size=6, max_size=6).map(small_frame),
    st.just(HDR),
    st.just(HDR[:1]),
    st.binary(max_size=12),
    st.lists(st.sampled_from([0xAB, 0xCD, 0x00]), max_size=12).map(bytes),
)


@settings(max_examples=300, deadline=None)
@given(parts=st.lists(piece, max_size=60), cuts=cuts_st)
def test_vectorised_walk_equals_oracle(parts, cuts):
    buf = b"".join(parts)
    lex = FrameLexer(HDR, LEN, LEX_CRC)
    saved, crc_module._VECTOR_MIN_ROWS = crc_module._VECTOR_MIN_ROWS, 0  # force the numpy CRC
    try:
        frames, bad, keep_from = lex._scan_vectorised(buf)
    finally:
        crc_module._VECTOR_MIN_ROWS = saved
    ref_frames, ref_bad, ref_keep = python_scan(buf, HDR, LEN, LEX_CRC.calc, 2)
    assert [bytes(f) for f in frames] == ref_frames
    assert (bad, keep_from) == (ref_bad, ref_keep)
    # and split feeding (small-buffer Python path mixed with the vectorised one) agrees
    split = FrameLexer(HDR, LEN, LEX_CRC)
    pos = sorted({min(c, len(buf)) for c in cuts} | {0, len(buf)})
    got, nbad = [], 0
    for a, b in itertools.pairwise(pos):
        s = split.push(buf[a:b])
        got += [bytes(f) for f in s.frames]
        nbad += s.crc_rejects
    assert got == ref_frames and nbad == ref_bad and split.pending == len(buf) - ref_keep


@settings(max_examples=300, deadline=None)
@given(
    prefix=st.binary(max_size=12),
    bodies=st.lists(st.binary(min_size=6, max_size=6), min_size=2, max_size=40),
    tail=piece,
    dup=st.integers(0, 60),
)
def test_back_to_back_fast_path_equals_oracle(prefix, bodies, tail, dup):
    """Clean streams take the one-reshape path; it must give exactly what the walk gives,
    and stand aside (None) for the walk's special case, identical neighbours."""
    frames = [small_frame(b) for b in bodies]
    if dup < len(frames):
        frames.insert(dup, frames[dup])
    buf = prefix + b"".join(frames) + tail
    lex = FrameLexer(HDR, LEN, LEX_CRC)
    saved, crc_module._VECTOR_MIN_ROWS = crc_module._VECTOR_MIN_ROWS, 0  # force the numpy CRC
    try:
        fast = lex._scan_back_to_back(buf, np.frombuffer(buf, dtype=np.uint8))
        frames_v, bad, keep_from = lex._scan_vectorised(buf)
    finally:
        crc_module._VECTOR_MIN_ROWS = saved
    ref_frames, ref_bad, ref_keep = python_scan(buf, HDR, LEN, LEX_CRC.calc, 2)
    assert [bytes(f) for f in frames_v] == ref_frames and (bad, keep_from) == (ref_bad, ref_keep)
    distinct_neighbours = all(a[-2:] != b[-2:] for a, b in itertools.pairwise(frames))  # CRC bytes
    if buf.find(HDR) == len(prefix) and distinct_neighbours and len(tail) < LEN:
        assert fast is not None  # the common case really takes the fast path
    if fast is not None:
        assert [bytes(f) for f in fast[0]] == ref_frames and fast[1:] == (ref_bad, ref_keep)


# --- CAN ---------------------------------------------------------------------------
IMU_IDS = [0x310, 0x311, 0x312]


@st.composite
def can_messages(draw):
    out = []
    for _ in range(draw(st.integers(0, 60))):
        aid = draw(st.one_of(st.sampled_from(IMU_IDS), st.integers(0, 0x7FF)))
        out.append(can.Message(arbitration_id=aid, data=draw(st.binary(max_size=8)), is_extended_id=False))
    return out


def pending_frames(d: CanImuDriver) -> int:
    return sum(len(g) for g in d._pending.values())


@FUZZ
@given(msgs=can_messages(), cut=st.integers(0, 60))
def test_can_random_frames_accounted(msgs, cut):
    d = CanImuDriver(100.0)
    blk = ImuBlock.concat([d.feed_can(msgs[:cut]), d.feed_can(msgs[cut:])])
    n_imu = sum(m.arbitration_id in IMU_IDS for m in msgs)
    assert d.stats.frames_ok + d.stats.frames_rejected + pending_frames(d) == n_imu
    assert d.stats.flags["foreign_id"] == len(msgs) - n_imu
    assert d.stats.frames_ok == 3 * len(blk) and not d.stats.flags["internal_error"]


@FUZZ
@given(
    n=st.integers(1, 40),
    seed=st.integers(0, 2**31),
    rnd=st.randoms(use_true_random=False),
    p_drop=st.floats(0, 0.3),
    p_dup=st.floats(0, 0.3),
)
def test_can_dropped_duplicated_frames_accounted(n, seed, rnd, p_drop, p_dup):
    rng = np.random.default_rng(seed)
    # within the DBC's signal ranges (gyro +-2.147 rad/s): out-of-range values saturate on
    # encoding, as on the unit, and are another property than drop/duplicate accounting
    gyro = np.clip(rng.normal(0, 0.5, (n, 3)), -2.0, 2.0)
    blk = ImuBlock.from_arrays(np.arange(n) / 100.0, gyro, rng.normal(0, 5, (n, 3)))
    msgs = []
    for m in CanImuDriver(100.0).encode_can(blk):
        r = rnd.random()
        if r < p_drop:
            continue
        msgs += [m, m] if r < p_drop + p_dup else [m]
    d = CanImuDriver(100.0)
    got = d.feed_can(msgs)
    assert d.stats.frames_ok + d.stats.frames_rejected + pending_frames(d) == len(msgs)
    assert np.all(np.diff(got.t_s) > 0) and len(got) <= n
    idx = np.round(got.t_s * 100).astype(int)  # every emitted sample is the one that was sent
    np.testing.assert_allclose(got.gyro_rad_s, blk.gyro_rad_s[idx], atol=1e-9)


# --- CSV ---------------------------------------------------------------------------
csv_text = st.text(alphabet="0123456789.,-+e\nnaifx# \r", max_size=600)


@FUZZ
@given(text=csv_text, cuts=cuts_st)
def test_csv_random_text_accounted(text, cuts):
    data = text.encode()
    d = CsvDriver(1.0)
    blk = feed_split(d, data, cuts)
    lines = [ln.strip() for ln in data.split(b"\n")[:-1]]
    counted = [ln for ln in lines if ln and not ln.startswith(b"#")]
    assert d.stats.frames_ok + d.stats.frames_rejected == len(counted)
    assert np.all(np.diff(blk.t_s) > 0) and np.isfinite(blk.gyro_rad_s).all()
    assert not d.stats.flags["internal_error"]


def test_truncated_copy_whose_crc_byte_equals_the_next_header_yields():
    """The corner hypothesis found: a copy of another frame cut by its last byte, where
    that byte equals the first byte of the header that follows, checks; the real frame
    after it must still be taken, in both walks."""
    for name in CRC32_STREAM:
        probe = make(name, False)
        hdr = header_of(probe)
        frames = frames_of(probe, 400, 7)
        cut = [f for f in frames if f[-1] == hdr[0] and f.find(hdr, 1) < 0]
        assert cut, "no frame ends with the header's first byte in 400: widen the search"
        for vec in (False, True):
            d = make(name, vec)
            stream = frames[0] + cut[0][:-1] + b"".join(frames[1:20])  # 20 real frames
            got = d.feed(stream)
            assert len(got) == 20 and d.stats.frames_ok == 20, (name, vec, dict(d.stats.rejects))
            assert "duplicate" not in d.stats.rejects
            assert_bytes_accounted(d, len(stream))

"""The inertial link protocol: start character, frame layout, CRC, resyncing decoder.

Expected values are derived here from first principles (a bitwise CRC written in this
file, hand-laid bytes, binomial statistics), not read back from the module under test.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from itertools import combinations

import crcmod.predefined
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.errors import FrameError, ProtocolError
from protocol.inertial import (
    FRAME_LENGTH,
    REJECTION_REASONS,
    START_CHAR,
    SYNC,
    SYNC0,
    SYNC1,
    FrameFieldTypeError,
    FrameFlags,
    InertialFrameDecoder,
    SampleSetFrame,
    crc16,
    decode_frame,
)

# --------------------------------------------------------------------------- helpers


def crc16_ccitt_false_bitwise(data: bytes) -> int:
    """CRC-16/CCITT-FALSE by its definition: poly 0x1021, init 0xFFFF, MSB first, no xorout."""
    reg = 0xFFFF
    for byte in data:
        for i in range(7, -1, -1):
            bit = (byte >> i) & 1
            top = (reg >> 15) & 1
            reg = (reg << 1) & 0xFFFF
            if top ^ bit:
                reg ^= 0x1021
    return reg


def hamming(a: int, b: int) -> int:
    return bin(a ^ b).count("1")


def make_frames(n: int, seed: int) -> list[SampleSetFrame]:
    rng = np.random.default_rng(seed)
    codes = rng.integers(0, 1 << 24, size=(n, 4))
    status = rng.integers(0, 256, size=n)
    flags = rng.integers(0, 16, size=n)
    return [
        SampleSetFrame(
            sequence=i & 0xFFFF,
            set_index=i % 10,
            cycle=(i // 10) & 0xFFFF,
            ax=int(codes[i, 0]),
            ay=int(codes[i, 1]),
            az=int(codes[i, 2]),
            yaw_rate=int(codes[i, 3]),
            adc_status=int(status[i]),
            flags=FrameFlags(int(flags[i])),
        )
        for i in range(n)
    ]


def wire_corrupt(data: bytes, ber: float, rng: np.random.Generator) -> tuple[bytes, int]:
    """Send ``data`` over an 8N1 wire whose every bit (start, 8 data, stop) flips with p = ber.

    Bit k of byte j on the wire is 10*j + k: k = 0 is the start bit, 1..8 the data bits
    LSB first, 9 the stop bit. A flipped data bit flips that bit of the byte; a flipped
    start or stop bit is modelled as the byte being lost (the receiver reports a framing
    error and the firmware drops the byte). Returns the received bytes and the flip count.
    Flip positions are drawn as geometric gaps (an exact Bernoulli(ber) process), so
    the cost is proportional to the number of flips, not of bits.
    """
    n_bits = 10 * len(data)
    expected = n_bits * ber
    pos = np.cumsum(rng.geometric(ber, size=int(expected + 10 * math.sqrt(expected) + 100))) - 1
    while pos[-1] < n_bits:
        more = np.cumsum(rng.geometric(ber, size=int(expected) + 100)) + pos[-1]
        pos = np.concatenate([pos, more])
    pos = pos[pos < n_bits]
    byte_idx, bit = np.divmod(pos, 10)
    arr = np.frombuffer(data, dtype=np.uint8).copy()
    is_data = (bit >= 1) & (bit <= 8)
    np.bitwise_xor.at(arr, byte_idx[is_data], (1 << (bit[is_data] - 1)).astype(np.uint8))
    keep = np.ones(len(arr), dtype=bool)
    keep[byte_idx[~is_data]] = False
    return arr[keep].tobytes(), int(len(pos))


def feed_in_chunks(dec: InertialFrameDecoder, data: bytes, rng: np.random.Generator, max_chunk: int) -> list:
    out = []
    i = 0
    sizes = rng.integers(1, max_chunk + 1, size=len(data) // max(1, max_chunk // 2) + 2)
    k = 0
    while i < len(data):
        if k == len(sizes):
            sizes = rng.integers(1, max_chunk + 1, size=1024)
            k = 0
        n = int(sizes[k])
        k += 1
        out.extend(dec.feed_located(data[i : i + n]))
        i += n
    return out


def binomial_interval(n: int, p: float, coverage: float = 0.999) -> tuple[int, int]:
    """Exact central binomial interval [lo, hi] holding at least ``coverage`` probability."""
    k = np.arange(n + 1)
    logpmf = (
        math.lgamma(n + 1)
        - np.array([math.lgamma(x + 1) for x in k])
        - np.array([math.lgamma(n - x + 1) for x in k])
        + k * math.log(p)
        + (n - k) * math.log1p(-p)
    )
    cdf = np.cumsum(np.exp(logpmf - logpmf.max()))
    cdf /= cdf[-1]
    tail = (1 - coverage) / 2
    lo = int(np.searchsorted(cdf, tail))
    hi = int(np.searchsorted(cdf, 1 - tail))
    return lo, hi


def assert_counters_consistent(dec: InertialFrameDecoder) -> None:
    assert dec.bytes_received == dec.bytes_in_frames + dec.bytes_discarded + dec.buffered
    assert dec.buffered < dec.frame_length
    assert dec.bytes_in_frames == dec.frames_decoded * dec.frame_length


frames_st = st.builds(
    SampleSetFrame,
    sequence=st.integers(0, 0xFFFF),
    set_index=st.integers(0, 9),
    cycle=st.integers(0, 0xFFFF),
    ax=st.integers(0, 0xFFFFFF),
    ay=st.integers(0, 0xFFFFFF),
    az=st.integers(0, 0xFFFFFF),
    yaw_rate=st.integers(0, 0xFFFFFF),
    adc_status=st.integers(0, 0xFF),
    flags=st.integers(0, 15).map(FrameFlags),
)

# --------------------------------------------------------------------------- constants


def test_crc_is_ccitt_false_with_its_check_value() -> None:
    assert crc16(b"123456789") == 0x29B1
    assert crc16_ccitt_false_bitwise(b"123456789") == 0x29B1
    rng = np.random.default_rng(1)
    for _ in range(50):
        data = rng.integers(0, 256, size=int(rng.integers(0, 40))).astype(np.uint8).tobytes()
        assert crc16(data) == crc16_ccitt_false_bitwise(data)


def test_start_char_is_far_from_idle_line_noise_and_from_the_sync_bytes() -> None:
    # A low glitch of k bit times on an idle (high) line is read LSB first as k-1 zero
    # data bits then ones: 0xFF << (k-1). k = 1 reads 0xFF, k >= 9 reads 0x00 (a break).
    glitch_bytes = {(0xFF << j) & 0xFF for j in range(9)}
    assert {0xFF, 0x00, 0xFE, 0x80} <= glitch_bytes
    distances = {g: hamming(START_CHAR, g) for g in glitch_bytes}
    assert min(distances.values()) >= 2, distances  # the requirement: not one bit away
    assert min(distances.values()) == 4, distances  # what the module docstring claims
    assert hamming(START_CHAR, SYNC0) >= 2 and hamming(START_CHAR, SYNC1) >= 2
    assert hamming(START_CHAR, SYNC0) == 4 and hamming(START_CHAR, SYNC1) == 4
    assert SYNC == bytes((SYNC0, SYNC1)) and SYNC0 != SYNC1
    for s in (SYNC0, SYNC1):
        assert min(hamming(s, g) for g in glitch_bytes) >= 2


def test_frame_length_is_the_documented_23_bytes() -> None:
    # 2 sync + 2 seq + 1 set + 2 cycle + 4 x 3 codes + 1 status + 1 flags + 2 crc
    assert FRAME_LENGTH == 2 + 2 + 1 + 2 + 4 * 3 + 1 + 1 + 2 == 23


def test_encode_lays_out_bytes_as_documented() -> None:
    frame = SampleSetFrame(
        sequence=0x1234,
        set_index=7,
        cycle=0xBEEF,
        ax=0x800000,
        ay=0x7FFFFF,
        az=0x000001,
        yaw_rate=0xABCDEF,
        adc_status=0x0F,
        flags=FrameFlags.FREE_RUNNING | FrameFlags.RESET_SEEN,
    )
    body = bytes.fromhex("1234 07 BEEF 800000 7FFFFF 000001 ABCDEF 0F 09")
    crc = crc16_ccitt_false_bitwise(body)
    expected = bytes((0x4D, 0x2B)) + body + bytes((crc >> 8, crc & 0xFF))
    assert frame.encode() == expected
    assert len(expected) == FRAME_LENGTH
    assert decode_frame(expected) == frame
    assert frame.codes == (0x800000, 0x7FFFFF, 0x000001, 0xABCDEF)


def test_flag_bits_are_the_documented_ones() -> None:
    assert int(FrameFlags.FREE_RUNNING) == 0x01
    assert int(FrameFlags.MID_CYCLE_START) == 0x02
    assert int(FrameFlags.SINGLE_SYNC_MODE) == 0x04
    assert int(FrameFlags.RESET_SEEN) == 0x08


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("set_index", 10, r"^frame field set_index out of range: 10 \(allowed 0\.\.9\)$"),
        ("sequence", 0x10000, r"^frame field sequence out of range: 65536 \(allowed 0\.\.65535\)$"),
        ("ax", -1, r"^frame field ax out of range: -1 \(allowed 0\.\.16777215\)$"),
        ("adc_status", 256, r"^frame field adc_status out of range: 256 \(allowed 0\.\.255\)$"),
    ],
)
def test_out_of_range_fields_are_refused(field: str, value: int, message: str) -> None:
    kwargs = dict(sequence=0, set_index=0, cycle=0, ax=0, ay=0, az=0, yaw_rate=0)
    kwargs[field] = value
    with pytest.raises(FrameError, match=message) as info:
        SampleSetFrame(**kwargs)  # type: ignore[arg-type]
    assert isinstance(info.value, ValueError) and isinstance(info.value, ProtocolError)


def test_wrong_types_are_refused_before_ranges() -> None:
    with pytest.raises(FrameFieldTypeError, match=r"^frame field cycle must be an int, not float \(1\.5\)$") as info:
        SampleSetFrame(sequence=0, set_index=0, cycle=1.5, ax=0, ay=0, az=0, yaw_rate=0)  # type: ignore[arg-type]
    assert isinstance(info.value, TypeError) and isinstance(info.value, ProtocolError)
    with pytest.raises(FrameFieldTypeError, match=r"^frame field set_index must be an int, not bool"):
        SampleSetFrame(sequence=0, set_index=True, cycle=0, ax=0, ay=0, az=0, yaw_rate=0)


def test_reserved_flag_bits_are_refused() -> None:
    with pytest.raises(FrameError, match=r"^frame field flags has reserved or out-of-range bits: 0x10"):
        SampleSetFrame(sequence=0, set_index=0, cycle=0, ax=0, ay=0, az=0, yaw_rate=0, flags=0x10)  # type: ignore[arg-type]
    f = SampleSetFrame(sequence=0, set_index=0, cycle=0, ax=0, ay=0, az=0, yaw_rate=0, flags=0x05)  # type: ignore[arg-type]
    assert f.flags is not None and isinstance(f.flags, FrameFlags)
    assert f.flags == FrameFlags.FREE_RUNNING | FrameFlags.SINGLE_SYNC_MODE


def _with_body(body: bytes) -> bytes:
    crc = crc16_ccitt_false_bitwise(body)
    return SYNC + body + bytes((crc >> 8, crc & 0xFF))


def test_decode_frame_names_what_is_wrong_and_where() -> None:
    good = make_frames(1, seed=3)[0].encode()
    with pytest.raises(FrameError, match=r"^a frame is 23 bytes, not 22$"):
        decode_frame(good[:-1])
    with pytest.raises(FrameError, match=r"^bad sync byte at offset 1: 0x2a \(expected 0x2b\)$"):
        decode_frame(good[:1] + b"\x2a" + good[2:])
    bad_crc = good[:-1] + bytes((good[-1] ^ 0x01,))
    with pytest.raises(FrameError, match=r"^CRC mismatch at offset 21: frame says 0x[0-9a-f]{4}, bytes 2\.\.20 give"):
        decode_frame(bad_crc)
    body = bytearray(good[2:21])
    body[2] = 10
    with pytest.raises(FrameError, match=r"^set index 10 at frame offset 4 is impossible \(allowed 0\.\.9\)$"):
        decode_frame(_with_body(bytes(body)))
    body = bytearray(good[2:21])
    body[18] = 0x80
    with pytest.raises(FrameError, match=r"^reserved flag bits set at frame offset 20: 0x80$"):
        decode_frame(_with_body(bytes(body)))


def test_decode_frame_errors_carry_offset_and_reason() -> None:
    good = make_frames(1, seed=3)[0].encode()
    cases = [
        (good[:1] + b"\x00" + good[2:], 1, "bad-sync"),
        (good[:-1] + bytes((good[-1] ^ 0x80,)), 21, "bad-crc"),
        (good + b"\x00", None, "bad-length"),
    ]
    for raw, offset, reason in cases:
        with pytest.raises(FrameError) as info:
            decode_frame(raw)
        assert (info.value.offset, info.value.reason) == (offset, reason)
        assert reason in REJECTION_REASONS


# --------------------------------------------------------------------------- round trip


@settings(max_examples=200)
@given(frames=st.lists(frames_st, min_size=1, max_size=8), cuts=st.lists(st.integers(0, 200), max_size=10))
def test_round_trip_through_any_chunking(frames: list[SampleSetFrame], cuts: list[int]) -> None:
    stream = b"".join(f.encode() for f in frames)
    for f in frames:
        assert decode_frame(f.encode()) == f
    points = sorted({min(c, len(stream)) for c in cuts})
    pieces = [stream[a:b] for a, b in zip([0, *points], [*points, len(stream)])]
    dec = InertialFrameDecoder()
    located = [lf for piece in pieces for lf in dec.feed_located(piece)]
    assert [lf.frame for lf in located] == frames
    assert [lf.offset for lf in located] == [i * FRAME_LENGTH for i in range(len(frames))]
    assert dec.bytes_discarded == 0 and dec.candidates_rejected == 0
    assert_counters_consistent(dec)


@settings(max_examples=300)
@given(data=st.binary(max_size=600), split=st.integers(0, 600))
def test_arbitrary_bytes_never_raise_and_never_yield_a_bad_frame(data: bytes, split: int) -> None:
    dec = InertialFrameDecoder()
    located = dec.feed_located(data[:split]) + dec.feed_located(data[split:])
    for lf in located:
        raw = data[lf.offset : lf.offset + FRAME_LENGTH]
        assert raw == lf.frame.encode()
        assert raw[:2] == SYNC
        assert crc16_ccitt_false_bitwise(raw[2:21]) == int.from_bytes(raw[21:], "big")
    assert_counters_consistent(dec)


@settings(max_examples=300)
@given(
    garbage=st.binary(max_size=300),
    sync_heavy=st.lists(st.sampled_from([SYNC, SYNC[:1], b"\x00", b"\xff"]), max_size=20),
    frames=st.lists(frames_st, min_size=1, max_size=4),
    chunk=st.integers(1, 64),
)
def test_back_in_sync_within_one_frame_after_any_garbage(
    garbage: bytes, sync_heavy: list[bytes], frames: list[SampleSetFrame], chunk: int
) -> None:
    # Garbage rich in false syncs, then back-to-back frames: every frame starting after
    # the garbage is decoded, at its own offset.
    junk = garbage + b"".join(sync_heavy)
    stream = junk + b"".join(f.encode() for f in frames)
    dec = InertialFrameDecoder()
    located = [lf for i in range(0, len(stream), chunk) for lf in dec.feed_located(stream[i : i + chunk])]
    tail = located[-len(frames) :]
    assert [lf.frame for lf in tail] == frames
    assert [lf.offset for lf in tail] == [len(junk) + i * FRAME_LENGTH for i in range(len(frames))]
    assert_counters_consistent(dec)
    if len(located) == len(frames):  # no frame hidden in the garbage itself
        assert dec.bytes_discarded == len(junk)


def test_false_syncs_are_counted_and_cost_one_byte_each() -> None:
    frame = make_frames(1, seed=5)[0]
    junk = SYNC * 3  # three false syncs; each fails its check and slides one byte
    dec = InertialFrameDecoder()
    assert dec.feed(junk + frame.encode()) == [frame]
    assert dec.frames_crc_failed == 3
    assert dec.bytes_discarded == len(junk)
    assert_counters_consistent(dec)


def test_impossible_field_with_good_crc_is_rejected_and_counted() -> None:
    frame = make_frames(1, seed=6)[0]
    body = bytearray(frame.encode()[2:21])
    body[2] = 12  # set index 12 with a matching CRC
    forged = _with_body(bytes(body))
    dec = InertialFrameDecoder()
    assert dec.feed(forged + frame.encode()) == [frame]
    assert dec.frames_field_invalid == 1 and dec.frames_crc_failed == 0
    assert dec.bytes_discarded == FRAME_LENGTH
    assert_counters_consistent(dec)


def test_buffer_stays_bounded_on_a_long_sync_heavy_stream() -> None:
    dec = InertialFrameDecoder()
    for _ in range(200):
        dec.feed(SYNC * 50 + b"\x4d")
        assert dec.buffered < FRAME_LENGTH
    assert_counters_consistent(dec)


# --------------------------------------------------------------------------- bit errors


def _flip(frame_bytes: bytes, bits: tuple[int, ...]) -> bytes:
    b = bytearray(frame_bytes)
    for k in bits:
        b[k // 8] ^= 0x80 >> (k % 8)
    return bytes(b)


def test_every_1_and_2_bit_error_is_rejected_exhaustively() -> None:
    frames = make_frames(2, seed=7)
    victim, follower = frames[0].encode(), frames[1].encode()
    n_bits = 8 * FRAME_LENGTH
    patterns = [(i,) for i in range(n_bits)] + list(combinations(range(n_bits), 2))
    assert len(patterns) == 184 + 184 * 183 // 2
    for bits in patterns:
        dec = InertialFrameDecoder()
        located = dec.feed_located(_flip(victim, bits) + follower)
        # the damaged frame is never accepted, and the next one is always recovered
        assert [(lf.offset, lf.frame) for lf in located] == [(FRAME_LENGTH, frames[1])], bits


def test_every_3_bit_error_is_rejected() -> None:
    """Exhaustive over all C(168, 3) patterns in the CRC-covered part, by linearity.

    The CRC is affine in its input: crc(m ^ e) = crc(m) ^ L(e), with L linear and
    L(e) = crc of e with a zero initial value. A frame with error e in bytes 2..22
    passes iff L(e_body) equals e_crc. Writing s_k for the 16-bit syndrome of a single
    flipped bit k (L of that bit in the body; the bit itself in the CRC field), a 3-bit
    error {i, j, k} passes iff s_i ^ s_j ^ s_k == 0. Flips in the sync bytes make the
    frame unfindable at its offset and are covered by the decoder sample below.
    """
    crc_zero_init = crcmod.mkCrcFun(0x11021, initCrc=0, rev=False, xorOut=0)
    body_bits = 8 * 19
    syndromes: list[int] = []
    for k in range(body_bits):
        e = bytearray(19)
        e[k // 8] ^= 0x80 >> (k % 8)
        syndromes.append(crc_zero_init(bytes(e)))
    syndromes += [1 << (15 - k) for k in range(16)]  # flips of the CRC field itself
    assert len(syndromes) == 168
    # linearity cross-check against the real CRC on random messages and errors
    rng = np.random.default_rng(11)
    for _ in range(200):
        m = rng.integers(0, 256, size=19).astype(np.uint8).tobytes()
        e = rng.integers(0, 256, size=19).astype(np.uint8).tobytes()
        me = bytes(a ^ b for a, b in zip(m, e))
        assert crc16(me) == crc16(m) ^ crc_zero_init(e)
    assert all(s != 0 for s in syndromes)  # every 1-bit error detected
    assert len(set(syndromes)) == 168  # every 2-bit error detected
    index = {s: k for k, s in enumerate(syndromes)}
    undetected = [
        (i, j, index[syndromes[i] ^ syndromes[j]])
        for i, j in combinations(range(168), 2)
        if index.get(syndromes[i] ^ syndromes[j], -1) > j
    ]
    assert undetected == []
    # and a random sample of 3-bit errors anywhere in the frame, through the decoder
    frames = make_frames(2, seed=8)
    victim, follower = frames[0].encode(), frames[1].encode()
    for _ in range(4000):
        bits = tuple(int(b) for b in rng.choice(8 * FRAME_LENGTH, size=3, replace=False))
        dec = InertialFrameDecoder()
        located = dec.feed_located(_flip(victim, bits) + follower)
        assert [(lf.offset, lf.frame) for lf in located] == [(FRAME_LENGTH, frames[1])], bits


# --------------------------------------------------------------------------- link level


def _run_link(
    frames_bytes: list[bytes],
    ber: float,
    seed: int,
    decoder: InertialFrameDecoder,
    encode: Callable[[SampleSetFrame], bytes] = SampleSetFrame.encode,
) -> tuple[int, int, int]:
    """Returns (sent frames not decoded intact, corrupted frames accepted, bit flips)."""
    rng = np.random.default_rng(seed)
    received, flips = wire_corrupt(b"".join(frames_bytes), ber, rng)
    located = feed_in_chunks(decoder, received, rng, max_chunk=512)
    assert_counters_consistent(decoder)
    sent = set(frames_bytes)
    decoded = [encode(lf.frame) for lf in located]
    corrupted_accepted = sum(1 for d in decoded if d not in sent)
    lost = len(frames_bytes) - (len(decoded) - corrupted_accepted)
    return lost, corrupted_accepted, flips


def test_ber_1e_2_loss_rate_matches_theory_and_nothing_corrupt_gets_through() -> None:
    # Every bit of the 10 on the wire per byte may flip, so a frame survives iff none of
    # its 10 * FRAME_LENGTH = 230 bits flipped: P(loss) = 1 - (1 - BER)^230 = 0.9011.
    # (A surviving frame is always found: a failed candidate costs one byte, so damaged
    # neighbours cannot swallow it, short of a 2^-16 false accept.)
    ber, n = 1e-2, 20_000
    frames = [f.encode() for f in make_frames(n, seed=21)]
    lost, corrupted, flips = _run_link(frames, ber, seed=22, decoder=InertialFrameDecoder())
    p_loss = 1 - (1 - ber) ** (10 * FRAME_LENGTH)
    lo, hi = binomial_interval(n, p_loss)
    assert corrupted == 0
    assert lo <= lost <= hi, (lost, lo, hi, p_loss * n)
    # the wire model flipped bits at the requested rate (sanity of the harness itself)
    mean = 10 * FRAME_LENGTH * n * ber
    assert abs(flips - mean) < 5 * math.sqrt(mean)


def test_ber_1e_4_none_accepted_in_100k_frames() -> None:
    ber, n = 1e-4, 100_000
    frames = [f.encode() for f in make_frames(n, seed=31)]
    lost, corrupted, _ = _run_link(frames, ber, seed=32, decoder=InertialFrameDecoder())
    assert corrupted == 0
    lo, hi = binomial_interval(n, 1 - (1 - ber) ** (10 * FRAME_LENGTH))
    assert lo <= lost <= hi, (lost, lo, hi)


# A deliberately weak variant: the same frame with an 8-bit CRC. The link test above must
# be able to fail, and this shows it does: with CRC-8 corrupted frames get accepted.

_crc8 = crcmod.predefined.mkPredefinedCrcFun("crc-8")


def _crc8_encode(frame: SampleSetFrame) -> bytes:
    body = frame.encode_body()
    return SYNC + body + bytes((_crc8(body),))


class _Crc8Decoder(InertialFrameDecoder):
    CHECK_SIZE = 1

    def _check(self, body: bytes) -> bytes:
        return bytes((_crc8(body),))


def test_crc8_variant_lets_corrupted_frames_through_at_ber_1e_2() -> None:
    assert _crc8(b"123456789") == 0xF4  # crc-8 (poly 0x07) check value
    ber, n = 1e-2, 20_000
    frames = [_crc8_encode(f) for f in make_frames(n, seed=21)]
    dec = _Crc8Decoder()
    assert dec.frame_length == FRAME_LENGTH - 1
    lost, corrupted, _ = _run_link(frames, ber, seed=22, decoder=dec, encode=_crc8_encode)
    # roughly one damaged candidate in 256 passes an 8-bit check
    assert corrupted > 0, "an 8-bit CRC should let some corrupted frames through at BER 1e-2"

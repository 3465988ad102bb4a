"""The AD7739 model: timing from the datasheet formulas, register protocol, RDY, coding, noise.

Expected values are computed here from the datasheet figures (conversion-time formulas,
phase lengths, coding rules, AN-626's checksum sequence), and the chip is driven the way
a driver drives it: through SPI bytes only, register widths written out in this file.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from emulator.hw.ad7739 import AD7739, AD7739IndexError, AD7739TimeError, Mode
from emulator.hw.errors import HardwareError, HardwareTypeError
from emulator.sim.clock import QuartzClock
from emulator.sim.time import PS_PER_S, microseconds

F_MCLK = 6_144_000
US = 10**6  # ps per microsecond

# register addresses and widths (bytes) from the datasheet's register map
IO_PORT, REVISION, TEST, ADC_STATUS, CHECKSUM, ADC_ZS, ADC_FS = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x07
DATA, CH_ZS, CH_FS, CH_STATUS, CH_SETUP, CONV_TIME, MODE = 0x08, 0x10, 0x18, 0x20, 0x28, 0x30, 0x38
WIDTH = {IO_PORT: 1, REVISION: 1, TEST: 3, ADC_STATUS: 1, CHECKSUM: 2, ADC_ZS: 3, ADC_FS: 3}
for _n in range(8):
    # data registers: 3 bytes with 24/16 BIT = 1 (what the tests configure), 2 with 0
    WIDTH.update({DATA + _n: 3, CH_ZS + _n: 3, CH_FS + _n: 3, CH_STATUS + _n: 1, CH_SETUP + _n: 1, CONV_TIME + _n: 1, MODE + _n: 1})
# bits
RDYFN = 0x08
ENABLE, STAT_OPT = 0x08, 0x10
CHOP = 0x80
MD_IDLE, MD_CONT, MD_SINGLE, MD_ADC_ZS_CAL, MD_CH_ZS_CAL = 0x00, 0x20, 0x40, 0x80, 0xC0
DUMP, BIT24, CLAMP = 0x08, 0x02, 0x01
RNG_PM1V25, RNG_0_1V25, RNG_PM0V625, RNG_PM2V5, RNG_0_2V5 = 0b000, 0b001, 0b010, 0b100, 0b101


class Driver:
    """A minimal firmware driver: every access is a comms byte plus the register's bytes."""

    def __init__(self, adc: AD7739) -> None:
        self.adc = adc

    def write(self, t: int, addr: int, value: int, width: int | None = None) -> None:
        n = WIDTH[addr] if width is None else width
        out = self.adc.spi_transfer(t, bytes((addr,)) + value.to_bytes(n, "big"))
        assert out == bytes(1 + n)

    def read(self, t: int, addr: int, width: int | None = None) -> int:
        n = WIDTH[addr] if width is None else width
        out = self.adc.spi_transfer(t, bytes((0x40 | addr,)) + bytes(n))
        return int.from_bytes(out[1:], "big")

    def reset(self, t: int) -> None:
        self.adc.spi_transfer(t, b"\xff\xff\xff\xff")

    def setup_channels(self, t: int, channels: list[int], setup: int, conv_time: int, mode_bits: int = BIT24) -> None:
        for ch in channels:
            self.write(t, CH_SETUP + ch, setup | ENABLE)
            self.write(t, CONV_TIME + ch, conv_time)
            self.write(t, MODE + ch, MD_IDLE | mode_bits)  # per-channel 24-bit / clamp


class RecordingInput:
    """An analog input that checks each channel's windows come in order, never twice."""

    def __init__(self, volts: Callable[[int, int, int], float] | dict[int, float] | float = 0.0) -> None:
        self.volts = volts
        self.calls: list[tuple[int, int, int]] = []
        self._last_end: dict[int, int] = {}

    def __call__(self, ch: int, t0: int, t1: int) -> float:
        assert isinstance(t0, int) and isinstance(t1, int) and t1 > t0
        assert t0 >= self._last_end.get(ch, -1), (ch, t0, self._last_end.get(ch))
        self._last_end[ch] = t1
        self.calls.append((ch, t0, t1))
        if callable(self.volts):
            return self.volts(ch, t0, t1)
        if isinstance(self.volts, dict):
            return self.volts.get(ch, 0.0)
        return float(self.volts)


def make(
    offset_ppm: float = 0.0, volts: object = 0.0, noise: float = 5.0, seed: int = 1, history: int = 256
) -> tuple[AD7739, Driver, RecordingInput, QuartzClock]:
    clk = QuartzClock("ad7739-mclk", F_MCLK, offset_ppm=offset_ppm)
    inp = RecordingInput(volts)  # type: ignore[arg-type]
    adc = AD7739(clk, inp, np.random.default_rng(seed), noise_uv_rms=noise, history=history)
    return adc, Driver(adc), inp, clk


def t_conv_s(chop: bool, fw: int, f: float = F_MCLK) -> float:
    """Datasheet formula: (128·FW + 249)/f with CHOP, (64·FW + 206)/f without."""
    return (128 * fw + 249) / f if chop else (64 * fw + 206) / f


T0 = microseconds(100)

# --------------------------------------------------------------------------- timing


def _four_channel_span(chop: bool, fw: int, offset_ppm: float = 0.0) -> tuple[int, AD7739]:
    adc, drv, _, _ = make(offset_ppm)
    drv.reset(T0)
    drv.setup_channels(T0, [0, 1, 2, 3], RNG_PM1V25, (CHOP if chop else 0) | fw)
    drv.write(T0, IO_PORT, RDYFN)
    drv.write(T0, MODE, MD_CONT | BIT24)
    convs = [adc.conversion_at(k) for k in range(4)]
    assert [c.channel for c in convs] == [0, 1, 2, 3]
    for a, b in zip(convs, convs[1:]):
        assert b.start_ps == a.end_ps  # back to back
    return convs[3].end_ps - convs[0].start_ps, adc


def test_four_channels_fw46_chop_on_take_3995_4_us() -> None:
    span, adc = _four_channel_span(True, 46)
    expected_s = 4 * t_conv_s(True, 46)
    assert abs(expected_s * 1e6 - 3995.44) < 0.01  # 4 x 998.86 us, the paper's "4 ms"
    assert abs(span - expected_s * PS_PER_S) <= 1 * US
    assert abs(span - round(expected_s * PS_PER_S)) <= 2  # exact to the ps rounding
    # with RDYFN = 1 RDY falls when the fourth conversion ends
    assert adc.next_rdy_low_after(T0) == adc.conversion_at(3).end_ps


def test_four_channels_fw93_chop_off_take_4009_1_us() -> None:
    span, _ = _four_channel_span(False, 93)
    expected_s = 4 * t_conv_s(False, 93)
    assert abs(expected_s * 1e6 - 4009.11) < 0.01
    assert abs(span - expected_s * PS_PER_S) <= 1 * US


def test_a_fast_mclk_shortens_the_scan_by_its_ppm() -> None:
    nominal, _ = _four_channel_span(True, 46)
    fast, adc = _four_channel_span(True, 46, offset_ppm=100.0)
    assert abs(fast / nominal - 1 / (1 + 100e-6)) < 1e-9
    assert nominal - fast == pytest.approx(nominal * 100e-6, rel=1e-3)  # ~0.4 us
    # measured-duration counters agree with the conversions that ran
    adc.advance_to(adc.conversion_at(3).end_ps)
    stats = adc.conversion_stats[2]
    assert stats.count == 1 and stats.mean_ps == pytest.approx(t_conv_s(True, 46) * PS_PER_S / (1 + 1e-4), abs=2)


def test_sampling_windows_and_centroid_follow_the_phase_breakdown() -> None:
    adc, drv, inp, clk = make()
    drv.reset(T0)
    drv.setup_channels(T0, [0], RNG_PM1V25, CHOP | 46)
    drv.setup_channels(T0, [1], RNG_PM1V25, 93)  # CHOP off
    drv.write(T0, MODE, MD_CONT | BIT24)
    c0 = clk.cycles_at(T0) + 1  # first MCLK edge after the mode write
    a, b = adc.conversion_at(0), adc.conversion_at(1)
    toc = clk.time_of_cycle
    # CHOP on: settle 44, sample 64·FW, settle 42, sample 64·FW, scale 163
    n = 64 * 46
    assert a.sample_windows_ps == ((toc(c0 + 44), toc(c0 + 44 + n)), (toc(c0 + 86 + n), toc(c0 + 86 + 2 * n)))
    assert a.end_ps == toc(c0 + 86 + 2 * n + 163) == toc(c0 + 128 * 46 + 249)
    mid_cycles = c0 + 44 + n + 21  # the gap's middle: both windows' centroid
    assert abs(a.centroid_ps - toc(mid_cycles)) <= 1
    # CHOP off: settle 43, sample 64·FW, scale 163
    s1 = c0 + 128 * 46 + 249
    assert b.sample_windows_ps == ((toc(s1 + 43), toc(s1 + 43 + 64 * 93)),)
    assert b.end_ps == toc(s1 + 64 * 93 + 206)
    assert abs(b.centroid_ps - (toc(s1 + 43) + toc(s1 + 43 + 64 * 93)) / 2) <= 1
    # the input is integrated over exactly those windows, once each
    adc.advance_to(b.end_ps)
    assert inp.calls == [(0, *a.sample_windows_ps[0]), (0, *a.sample_windows_ps[1]), (1, *b.sample_windows_ps[0])]


# --------------------------------------------------------------------------- protocol


def test_32_ones_reset_and_checksum_sequence_of_an626() -> None:
    adc, drv, _, _ = make()
    drv.write(T0, CH_SETUP + 3, 0x0D)
    assert drv.read(T0, CH_SETUP + 3) == 0x0D
    drv.adc.spi_transfer(T0, b"\x00")  # a comms write to the comms register: no access
    drv.reset(T0)
    assert adc.interface_resets == 1
    # AN-626: after a reset the checksum register reads 0xE45E, then 0x4691, then 0x9AEB
    assert [drv.read(T0, CHECKSUM) for _ in range(3)] == [0xE45E, 0x4691, 0x9AEB]
    assert drv.read(T0, CH_SETUP + 3) == 0x00  # back to its default
    # the 32 ones may straddle bytes: 0x0F + 3 x 0xFF + 0xF0 holds 4 + 24 + 4 ones
    drv.write(T0, CH_SETUP + 3, 0x0D)
    adc.spi_transfer(T0, b"\x0f\xff\xff\xff\xf0")
    assert adc.interface_resets == 2
    assert drv.read(T0, CH_SETUP + 3) == 0x00
    # 31 ones do not reset
    adc.spi_transfer(T0, b"\x7f\xff\xff\xff")
    assert adc.interface_resets == 2


def test_read_only_registers_ignore_writes_and_keep_the_interface_in_step() -> None:
    adc, drv, _, _ = make()
    drv.reset(T0)
    rev = drv.read(T0, REVISION)
    assert rev & 0x0F == 0x5  # the family identification nibble [P]
    for addr, width, value in [(REVISION, 1, 0xAA), (ADC_STATUS, 1, 0xFF), (CH_STATUS + 2, 1, 0x13), (DATA + 1, 2, 0x1234)]:
        drv.write(T0, addr, value, width)
    assert adc.read_only_writes == 4
    assert [w.reason for w in adc.ignored_write_log] == ["read-only"] * 4
    assert [w.address for w in adc.ignored_write_log] == [REVISION, ADC_STATUS, CH_STATUS + 2, DATA + 1]
    assert drv.read(T0, REVISION) == rev
    assert drv.read(T0, ADC_STATUS) == 0x00
    assert drv.read(T0, CH_STATUS + 2) == 0x40  # CH2..0 = 2, nothing else
    assert drv.read(T0, DATA + 1, 2) == 0x8000  # default data 0x800000, 16-bit
    # and the next access still lands on the right register
    drv.write(T0, CONV_TIME + 5, 0x9A)
    assert drv.read(T0, CONV_TIME + 5) == 0x9A


def test_defaults_after_reset() -> None:
    adc, drv, _, _ = make()
    drv.reset(T0)
    assert drv.read(T0, CH_STATUS + 5) == 0x20 * 5  # datasheet: 0x20 x channel number
    assert drv.read(T0, DATA + 0, 2) == 0x8000
    assert drv.read(T0, MODE + 0) & 0xE0 == MD_IDLE
    assert adc.mode is Mode.IDLE


def _driver_init(volts: object = 0.0, rdyfn: bool = False, channels: tuple[int, ...] = (0, 1, 2, 3),
                 mode_bits: int = BIT24, rng_bits: int = RNG_PM1V25, **kw: object) -> tuple[AD7739, Driver, RecordingInput, QuartzClock, int]:
    """32-ones reset, ADC zero-scale self-calibration, channel setup, conversion time."""
    adc, drv, inp, clk = make(volts=volts, **kw)  # type: ignore[arg-type]
    t = T0
    drv.reset(t)
    drv.write(t, IO_PORT, RDYFN if rdyfn else 0)
    drv.write(t, MODE + 0, MD_ADC_ZS_CAL | BIT24)
    assert not adc.rdy_is_low(t)
    done = adc.next_rdy_low_after(t)
    assert done is not None
    # [P] one conversion time of the addressed channel (default register 0x91: CHOP, FW 17)
    edges = clk.cycles_at(t) + 1 + 128 * 17 + 249
    assert done == clk.time_of_cycle(edges)
    assert not adc.rdy_is_low(done - 1) and adc.rdy_is_low(done)
    t = done
    assert drv.read(t, MODE + 0) & 0xE0 == MD_IDLE  # back to idle by itself
    assert abs(drv.read(t, ADC_ZS) - 0x800000) < 1000  # a plausible offset word
    drv.read(t, DATA + 0)  # clears the calibration's RDY
    drv.setup_channels(t, list(channels), rng_bits, CHOP | 46, mode_bits)
    return adc, drv, inp, clk, t


def test_status_bits_clear_on_data_read_and_rdy_with_rdyfn_0() -> None:
    adc, drv, _, clk, t = _driver_init()
    drv.write(t, MODE + 0, MD_CONT | BIT24)
    c0 = clk.cycles_at(t) + 1
    ends = [clk.time_of_cycle(c0 + 6137 * (k + 1)) for k in range(4)]
    scale1 = clk.time_of_cycle(c0 + 6137 * 2 - 163)  # scaling phase of conversion 1
    assert adc.next_rdy_low_after(t) == ends[0]
    assert not adc.rdy_is_low(ends[0] - 1)
    assert adc.rdy_is_low(ends[0])  # any channel unread: low
    assert adc.rdy_is_low(scale1 - 1)
    assert not adc.rdy_is_low(scale1)  # forced high while scaling
    assert not adc.rdy_is_low(ends[1] - 1)
    assert adc.rdy_is_low(ends[1])
    tr = ends[3] + 10 * US
    assert drv.read(tr, ADC_STATUS) == 0x0F
    drv.read(tr, DATA + 1)
    assert drv.read(tr, ADC_STATUS) == 0x0D  # reading channel 1's data cleared bit 1
    assert adc.rdy_is_low(tr)
    for ch in (0, 2, 3):
        drv.read(tr, DATA + ch)
    assert drv.read(tr, ADC_STATUS) == 0x00 and not adc.rdy_is_low(tr)
    # the scan goes on: channel 0 again, then 1 ...
    assert adc.next_rdy_low_after(tr) == clk.time_of_cycle(c0 + 6137 * 5)


def test_rdy_with_rdyfn_1_waits_for_every_scanned_channel() -> None:
    adc, drv, _, clk, t = _driver_init(rdyfn=True)
    drv.write(t, MODE + 0, MD_CONT | BIT24)
    c0 = clk.cycles_at(t) + 1
    ends = [clk.time_of_cycle(c0 + 6137 * (k + 1)) for k in range(8)]
    for k in range(3):
        assert not adc.rdy_is_low(ends[k])
    assert adc.next_rdy_low_after(t) == ends[3]
    assert adc.rdy_is_low(ends[3])
    drv.read(ends[3], DATA + 0)
    assert not adc.rdy_is_low(ends[3])  # channel 0 read: no longer all unread
    assert adc.next_rdy_low_after(ends[3]) == ends[4]  # channel 0 again completes the set


def test_scan_order_wraps_around_from_the_channel_written() -> None:
    adc, drv, _, _, t = _driver_init()
    drv.write(t, MODE + 2, MD_CONT | BIT24)
    assert [adc.conversion_at(k).channel for k in range(9)] == [2, 3, 0, 1, 2, 3, 0, 1, 2]
    # starting at a channel that is not enabled: the next enabled one, with wrap-around
    adc2, drv2, _, _, t2 = _driver_init(channels=(1, 3, 6))
    drv2.write(t2, MODE + 7, MD_CONT | BIT24)
    assert [adc2.conversion_at(k).channel for k in range(6)] == [1, 3, 6, 1, 3, 6]
    drv2.write(t2, MODE + 4, MD_CONT | BIT24)
    assert [adc2.conversion_at(k).channel for k in range(4)] == [6, 1, 3, 6]


def test_dump_mode_prepends_the_channel_status_byte() -> None:
    volts = {0: 0.5, 1: -0.5}
    adc, drv, _, _, t = _driver_init(volts=volts, channels=(0, 1), mode_bits=BIT24 | DUMP)
    drv.write(t, MODE + 0, MD_CONT | BIT24 | DUMP)
    tr = adc.conversion_at(1).end_ps
    raw = adc.spi_transfer(tr, bytes((0x40 | DATA + 1, 0, 0, 0, 0)))
    status, code = raw[1], int.from_bytes(raw[2:], "big")
    # CH2..0 = 1, 0/P0 = 0, RDY = 1 (unread), NOREF = 0, SIGN = 1 (negative), OVR = 0
    assert status == (1 << 5) | 0x08 | 0x02
    assert abs(code - round((1 << 23) * (1 - 0.5 / 1.25))) < 200
    raw0 = adc.spi_transfer(tr, bytes((0x40 | DATA + 0, 0, 0, 0, 0)))
    assert raw0[1] == (0 << 5) | 0x08  # positive, in range
    # with Stat OPT set, bit 3 shows P1 instead of RDY
    drv.write(tr, CH_SETUP + 1, ENABLE | STAT_OPT | RNG_PM1V25)
    assert drv.read(tr, CH_STATUS + 1) & 0x08 == 0


@pytest.mark.parametrize("clamp", [True, False])
def test_clamp_saturates_otherwise_the_code_wraps_and_ovr_is_set(clamp: bool) -> None:
    v = 1.5  # beyond +1.25 V
    bits = BIT24 | (CLAMP if clamp else 0)
    adc, drv, _, _, t = _driver_init(volts=v, channels=(0,), mode_bits=bits, noise=0.0)
    drv.write(t, MODE + 0, MD_CONT | bits)
    tr = adc.conversion_at(0).end_ps
    code = drv.read(tr, DATA + 0, 3)
    ideal = round((1 << 23) * (1 + v / 1.25))
    assert ideal > 0xFFFFFF
    assert code == (0xFFFFFF if clamp else ideal & 0xFFFFFF)
    assert drv.read(tr, CH_STATUS + 0) & 0x01  # OVR
    assert drv.read(tr, CH_STATUS + 0) & 0x02 == 0  # SIGN: positive


@pytest.mark.parametrize(
    ("rng_bits", "v", "fs", "bipolar"),
    [(RNG_PM1V25, 0.3125, 1.25, True), (RNG_PM1V25, -0.8, 1.25, True), (RNG_PM0V625, 0.2, 0.625, True),
     (RNG_PM2V5, -2.0, 2.5, True), (RNG_0_2V5, 1.7, 2.5, False), (RNG_0_1V25, 0.01, 1.25, False)],
)
def test_coding_of_a_known_input(rng_bits: int, v: float, fs: float, bipolar: bool) -> None:
    adc, drv, _, _, t = _driver_init(volts=v, channels=(0,), rng_bits=rng_bits)
    drv.write(t, MODE + 0, MD_CONT | BIT24)
    conv = adc.conversion_at(0)
    code = drv.read(conv.end_ps, DATA + 0, 3)
    lsb = fs / (1 << 23) if bipolar else fs / (1 << 24)
    volts = (code - (1 << 23)) * lsb if bipolar else code * lsb
    sigma = 5e-6 * math.sqrt(1e-3 / t_conv_s(True, 46))
    assert abs(volts - v) <= lsb + 5 * sigma
    if bipolar and v == 0.3125:
        assert abs(code - 0xA00000) <= 1 + 5 * sigma / lsb  # 0.3125 V = FS/4 above mid-scale
    # 16-bit mode: the same code shifted
    drv.write(conv.end_ps, MODE + 0, MD_IDLE)  # stop, keep 16-bit for channel 0
    assert drv.read(conv.end_ps, DATA + 0, 2) == code >> 8


def test_noise_rms_is_the_configured_value_scaled_to_the_conversion_time() -> None:
    n = 2000
    adc, drv, _, _, t = _driver_init(volts=0.1, channels=(0,), history=n)
    drv.write(t, MODE + 0, MD_CONT | BIT24)
    adc.advance_to(adc.conversion_at(n - 1).end_ps)
    codes = np.array([c.code for c in adc.history], dtype=float)
    assert len(codes) == n
    lsb = 1.25 / (1 << 23)
    measured = float(np.std(codes, ddof=1)) * lsb
    configured = 5e-6 * math.sqrt(1e-3 / t_conv_s(True, 46))
    assert abs(measured / configured - 1) < 0.10, (measured, configured)
    # and the mean is the input (offset binary)
    assert abs(float(np.mean(codes)) * lsb - 1.25 - 0.1) < 4 * configured / math.sqrt(n) + lsb


def test_noise_scales_with_conversion_time() -> None:
    sig = {}
    for fw in (23, 92):
        adc, drv, _, _ = make(volts=0.0, history=1000)
        drv.reset(T0)
        drv.setup_channels(T0, [0], RNG_PM1V25, CHOP | fw)
        drv.write(T0, MODE, MD_CONT | BIT24)
        adc.advance_to(adc.conversion_at(999).end_ps)
        sig[fw] = float(np.std([c.code for c in adc.history]))
    ratio = math.sqrt(t_conv_s(True, 92) / t_conv_s(True, 23))  # ~2: 4x longer, half the noise
    assert abs(sig[23] / sig[92] / ratio - 1) < 0.15


def test_single_conversion_then_idle() -> None:
    adc, drv, _, clk, t = _driver_init(volts={5: 0.25}, channels=())
    drv.setup_channels(t, [5], RNG_PM1V25, CHOP | 46)
    drv.write(t, CH_SETUP + 5, RNG_PM1V25)  # not enabled: single conversion does not care
    drv.write(t, MODE + 5, MD_SINGLE | BIT24)
    done = adc.next_rdy_low_after(t)
    assert done == clk.time_of_cycle(clk.cycles_at(t) + 1 + 6137)
    assert drv.read(done, MODE + 5) & 0xE0 == MD_IDLE
    assert abs(drv.read(done, DATA + 5) - round((1 << 23) * 1.2)) < 200
    assert adc.next_rdy_low_after(done) is None  # nothing more will come
    with pytest.raises(AD7739IndexError, match=r"^no conversion 1 in scan"):
        adc.conversion_at(1)


def test_idle_stops_conversions_and_abandons_the_one_in_progress() -> None:
    adc, drv, inp, _, t = _driver_init(channels=(0, 1))
    drv.write(t, MODE + 0, MD_CONT | BIT24)
    mid = adc.conversion_at(1).start_ps + 300 * US
    drv.write(mid, MODE + 0, MD_IDLE | BIT24)
    assert adc.conversions_abandoned == 1
    drv.read(mid, DATA + 0)
    assert adc.next_rdy_low_after(mid) is None
    adc.advance_to(mid + 10 * PS_PER_S // 1000)
    assert adc.conversion_stats[0].count == 1 and adc.conversion_stats[1].count == 0
    assert [c for c, *_ in inp.calls if c in (0, 1)] == [0, 0]  # channel 1 never integrated


def test_calibration_registers_ignore_writes_while_converting() -> None:
    adc, drv, _, _, t = _driver_init(channels=(0,))
    drv.write(t, CH_FS + 0, 0x234567)
    assert drv.read(t, CH_FS + 0) == 0x234567
    drv.write(t, MODE + 0, MD_CONT | BIT24)
    drv.write(t, CH_FS + 0, 0x111111)
    assert adc.cal_writes_ignored == 1 and drv.read(t, CH_FS + 0) == 0x234567
    drv.write(t, CH_SETUP + 0, RNG_PM2V5 | ENABLE)
    assert adc.config_writes_while_converting == 1


def test_channel_zero_scale_system_calibration_measures_the_input() -> None:
    v = 0.0125  # 1 % of the ±1.25 V range
    adc, drv, _, _, t = _driver_init(volts={0: v}, channels=(0,), noise=0.0)
    drv.write(t, MODE + 0, MD_CH_ZS_CAL | BIT24)
    done = adc.next_rdy_low_after(t)
    assert done is not None
    assert drv.read(done, CH_ZS + 0) == round(v / (1.25 / (1 << 23)))
    assert adc.mode is Mode.IDLE


def test_codes_do_not_depend_on_how_often_the_chip_is_queried() -> None:
    # Pure queries must not consume noise or analog input: same seed, same codes.
    results = []
    for busy in (False, True):
        adc, drv, _, _, t = _driver_init(volts=0.2, channels=(0, 1))
        drv.write(t, MODE + 0, MD_CONT | BIT24)
        end = adc.conversion_at(7).end_ps
        if busy:
            for tq in range(t, end, 137 * US):
                adc.rdy_is_low(tq)
                adc.next_rdy_low_after(tq)
                adc.conversions_between(t, tq + 3000 * US)
        adc.advance_to(end)
        results.append([c.code for c in adc.history])
    assert results[0] == results[1]


def test_time_must_not_go_backwards_and_types_are_checked() -> None:
    adc, drv, _, _ = make()
    drv.reset(T0)
    with pytest.raises(AD7739TimeError, match=r"^AD7739: asked about t = 99 ps, before its last SPI activity"):
        adc.rdy_is_low(99)
    with pytest.raises(HardwareTypeError, match=r"time must be an int number of picoseconds, not 1\.5"):
        adc.spi_transfer(1.5, b"")  # type: ignore[arg-type]
    with pytest.raises(HardwareTypeError, match=r"^mosi must be bytes, not str$"):
        adc.spi_transfer(T0, "ab")  # type: ignore[arg-type]
    with pytest.raises(HardwareError):
        AD7739(QuartzClock("c", F_MCLK), lambda c, a, b: 0.0, np.random.default_rng(0), noise_uv_rms=-1.0)


def _access(addr: int, value: int) -> bytes:
    return bytes((addr,)) + (value % (1 << (8 * WIDTH[addr]))).to_bytes(WIDTH[addr], "big")


_channel = st.integers(0, 7)
# Register-level pieces a driver would send, so scans and calibrations really run, mixed
# with raw bytes (garbage, 0xFF runs that reset, half accesses) that a fuzzer would send.
_pieces = st.one_of(
    st.binary(max_size=12),
    st.just(b"\xff\xff\xff\xff"),
    st.builds(lambda c, r, e: _access(CH_SETUP + c, r | (ENABLE if e else 0)), _channel, st.integers(0, 7), st.booleans()),
    st.builds(lambda c, chop, fw: _access(CONV_TIME + c, (CHOP if chop else 0) | fw), _channel, st.booleans(), st.integers(0, 127)),
    st.builds(lambda c, md, bits: _access(MODE + c, (md << 5) | bits), _channel, st.integers(0, 7), st.integers(0, 31)),
    st.builds(lambda c, md: _access(MODE + c, md | BIT24), _channel, st.sampled_from([MD_CONT, MD_SINGLE, MD_ADC_ZS_CAL])),
    st.builds(lambda c: _access(CH_SETUP + c, ENABLE), _channel),
    st.builds(lambda io: _access(IO_PORT, io), st.integers(0, 255)),
    st.builds(lambda c, w: bytes((0x40 | (DATA + c),)) + bytes(w), _channel, st.integers(0, 4)),
    st.builds(lambda a: bytes((0x40 | a,)) + bytes(3), st.integers(0, 0x3F)),
)


@settings(max_examples=150, deadline=None)
@given(
    chunks=st.lists(st.tuples(st.integers(0, 3000), st.lists(_pieces, max_size=4).map(b"".join)), max_size=40),
    seed=st.integers(0, 3),
)
def test_arbitrary_byte_streams_never_raise(chunks: list[tuple[int, bytes]], seed: int) -> None:
    adc, _, inp, _ = make(volts=lambda ch, a, b: 3.0 * math.sin(ch + a * 1e-9), seed=seed)
    t = T0
    for dt_us, data in chunks:
        t += dt_us * US
        out = adc.spi_transfer(t, data)
        assert len(out) == len(data)
        low = adc.rdy_is_low(t)
        nxt = adc.next_rdy_low_after(t)
        assert nxt is None or nxt >= t
        if low:
            assert nxt == t
        elif nxt is not None:
            assert adc.rdy_is_low(nxt) and not adc.rdy_is_low(nxt - 1)
        for c in adc.conversions_between(t - 5000 * US, t):
            assert c.start_ps < c.end_ps and c.code is not None and 0 <= c.code <= 0xFFFFFF
    # RecordingInput asserted in-order, non-repeated windows on every call
    assert all(t1 > t0 for _, t0, t1 in inp.calls)
    total = sum(s.count for s in adc.conversion_stats.values())
    assert total >= len([c for c in adc.history])


@settings(max_examples=100, deadline=None)
@given(
    chunks=st.lists(st.tuples(st.integers(0, 3000), st.lists(_pieces, max_size=4).map(b"".join)), max_size=30),
    seed=st.integers(0, 3),
)
def test_a_transaction_equals_its_bytes_one_transaction_each(chunks: list[tuple[int, bytes]], seed: int) -> None:
    """The protocol is a byte engine: cutting a transaction into single bytes changes nothing
    (what the whole-read shortcut of spi_transfer must keep)."""
    volts = lambda ch, a, b: 2.0 * math.sin(ch + a * 1e-9)  # noqa: E731
    whole, _, _, _ = make(volts=volts, seed=seed)
    split, _, _, _ = make(volts=volts, seed=seed)
    t = T0
    for dt_us, data in chunks:
        t += dt_us * US
        pieces = [bytes((b,)) for b in data] or [b""]  # an empty transaction still advances the chip
        assert whole.spi_transfer(t, data) == b"".join(split.spi_transfer(t, p) for p in pieces)
        assert whole.checksum == split.checksum
        assert [whole.peek_register(a, t) for a in (ADC_STATUS, CH_STATUS, CH_STATUS + 3, IO_PORT, MODE)] == \
            [split.peek_register(a, t) for a in (ADC_STATUS, CH_STATUS, CH_STATUS + 3, IO_PORT, MODE)]
    assert whole.spi_bytes == split.spi_bytes
    assert [c.code for c in whole.history] == [c.code for c in split.history]


def test_the_checksum_tables_equal_the_lfsr_bit_by_bit() -> None:
    """The byte-wise checksum update (two tables) equals eight single-bit LFSR steps: every
    state with a few bytes, and every byte with a spread of states."""
    from emulator.hw.ad7739 import _CHECKSUM_HIGH, _CHECKSUM_IN, _checksum_shift8

    def table(s: int, b: int) -> int:
        return ((s << 8) & 0xFFFF) ^ _CHECKSUM_HIGH[s >> 8] ^ _CHECKSUM_IN[b]

    for s in range(1 << 16):
        for b in (0x00, 0xFF, 0x5A, s & 0xFF):
            assert table(s, b) == _checksum_shift8(s, b)
    for s in range(0, 1 << 16, 257):
        for b in range(256):
            assert table(s, b) == _checksum_shift8(s, b)

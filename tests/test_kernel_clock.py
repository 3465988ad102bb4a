"""Kernel ordering, time units, random streams and quartz clocks, from first principles."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from emulator.sim import time as simtime
from emulator.sim.clock import CrystalCut, QuartzClock, TemperatureProfile
from emulator.sim.errors import ClockRangeError, InexactTimeError, SchedulingError
from emulator.sim.kernel import Kernel
from emulator.sim.rng import RandomStreams

# --------------------------------------------------------------------------- time units


def test_decimal_seconds_are_exact():
    assert simtime.seconds(0.1) == 100_000_000_000
    assert sum(simtime.seconds(0.1) for _ in range(10)) == simtime.seconds(1)
    assert simtime.microseconds("173.611111") == 173_611_111


def test_inexact_conversion_refused_unless_rounding_named():
    with pytest.raises(InexactTimeError, match=r"not a whole number of picoseconds .*name a rounding mode"):
        simtime.seconds(Fraction(1, 3))
    assert simtime.seconds(Fraction(1, 3), "floor") == 333_333_333_333
    assert simtime.seconds(Fraction(1, 3), "ceil") == 333_333_333_334
    assert simtime.seconds(Fraction(2, 3), "nearest") == 666_666_666_667
    assert simtime.from_fraction(Fraction(-5, 2), "nearest") == -3


# --------------------------------------------------------------------------- kernel


def test_events_ordered_by_time_priority_then_insertion():
    k = Kernel()
    log: list[str] = []
    k.schedule(10, log.append, "b", priority=1)
    k.schedule(10, log.append, "a", priority=0)
    k.schedule(10, log.append, "c", priority=1)
    k.schedule(5, log.append, "first")
    cancelled = k.schedule(7, log.append, "never")
    Kernel.cancel(cancelled)
    k.run()
    assert log == ["first", "a", "b", "c"]
    assert k.now == 10 and k.events_processed == 4


def test_run_until_leaves_later_events_and_sets_now():
    k = Kernel()
    log: list[int] = []
    for t in (1, 2, 3, 4):
        k.schedule(t * 1000, log.append, t)
    k.run(until=2500)
    assert log == [1, 2] and k.now == 2500
    k.run()
    assert log == [1, 2, 3, 4]


def test_scheduling_in_the_past_is_an_error():
    k = Kernel()
    k.schedule(100, lambda: None)
    k.run()
    with pytest.raises(SchedulingError, match=r"event at 50 ps is in the past \(now 100 ps\)"):
        k.schedule(50, lambda: None)


def test_observer_sees_every_event():
    k = Kernel()
    seen: list[int] = []
    k.observer = lambda t, cb, args: seen.append(t)
    for t in (3, 1, 2):
        k.schedule(t, lambda: None)
    k.run()
    assert seen == [1, 2, 3]


# --------------------------------------------------------------------------- random streams


def test_streams_are_named_not_ordered():
    a = RandomStreams(42)
    x1 = a.stream("gps").random(3)
    b = RandomStreams(42)
    b.stream("new-component").random(10)
    x2 = b.stream("gps").random(3)
    assert np.array_equal(x1, x2)
    assert not np.array_equal(x1, RandomStreams(43).stream("gps").random(3))


# --------------------------------------------------------------------------- clocks

profiles = st.one_of(
    st.floats(min_value=-40, max_value=85).map(lambda c: TemperatureProfile(c)),
    st.lists(st.floats(min_value=-40, max_value=85), min_size=2, max_size=5).map(
        lambda cs: TemperatureProfile([(i * 3600.0, c) for i, c in enumerate(cs)])
    ),
)


def make_clock(ppm: float, profile: TemperatureProfile, cut_err: float, seed: int) -> QuartzClock:
    return QuartzClock(
        "c",
        11_059_200,
        offset_ppm=ppm,
        cut=CrystalCut("at-cut", cut_angle_error_deg=cut_err),
        temperature=profile,
        aging_ppm_per_year=3.0,
        wander_ppm_per_sqrt_s=0.0035,
        rng=np.random.default_rng(seed),
        initial_phase=Fraction(seed % 97, 97),
        segment_ps=simtime.seconds(60),  # 24 h in 1440 segments keeps the test quick
    )


@settings(max_examples=40)
@given(
    ppm=st.floats(min_value=-500, max_value=500),
    profile=profiles,
    cut_err=st.floats(min_value=-0.2, max_value=0.2),
    seed=st.integers(0, 1000),
    t_s=st.floats(min_value=0, max_value=86_400),
    n_extra=st.integers(0, 10**6),
)
def test_clock_round_trips_and_monotonic(ppm, profile, cut_err, seed, t_s, n_extra):
    clk = make_clock(ppm, profile, cut_err, seed)
    t = simtime.seconds(t_s, "floor")
    n = clk.cycles_at(t)
    edge = clk.time_of_cycle(n)
    assert edge <= t  # the last edge at or before t
    assert clk.time_of_cycle(n + 1) > t
    assert clk.cycles_at(edge) == n
    m = n + n_extra
    assert clk.cycles_at(clk.time_of_cycle(m)) == m  # cycles -> time -> cycles is the identity
    assert clk.cycles_at(t + 1000) >= n and clk.time_of_cycle(m + 1) > clk.time_of_cycle(m)


@settings(max_examples=25)
@given(
    ppm=st.floats(min_value=-500, max_value=500),
    profile=profiles,
    cut_err=st.floats(min_value=-0.2, max_value=0.2),
    seed=st.integers(0, 1000),
    t0_s=st.floats(min_value=0, max_value=40_000),
    dur_s=st.floats(min_value=0, max_value=46_000),
)
def test_cycle_count_is_the_integral_of_the_frequency_model(ppm, profile, cut_err, seed, t0_s, dur_s):
    """Integrate f_nominal (1 + e_k) over the segments with exact rationals, in the test."""
    clk = make_clock(ppm, profile, cut_err, seed)
    t0 = simtime.seconds(t0_s, "floor")
    t1 = t0 + simtime.seconds(dur_s, "floor")
    seg = clk.segment_ps
    count = clk.cycles_at(t1) - clk.cycles_at(t0)
    clk.relative_error_at(t1)  # make sure the segments exist
    total = Fraction(0)
    k = t0 // seg
    while k * seg < t1:
        a, b = max(t0, k * seg), min(t1, (k + 1) * seg)
        rel = Fraction(clk._rel_error[k])
        total += 11_059_200 * (1 + rel) * Fraction(b - a, 10**12)
        k += 1
    assert abs(count - total) <= 1


@settings(max_examples=30)
@given(
    ppm=st.floats(min_value=-500, max_value=500),
    profile=profiles,
    seed=st.integers(0, 1000),
    forget_s=st.floats(min_value=0, max_value=40_000),
    later_s=st.lists(st.floats(min_value=0, max_value=40_000), min_size=1, max_size=8),
)
def test_a_clock_that_forgets_old_segments_converts_later_times_exactly_the_same(ppm, profile, seed, forget_s, later_s):
    """forget_before() drops history only: later conversions match a clock that kept it all,
    and times in the dropped segments raise rather than come out wrong."""
    kept = make_clock(ppm, profile, 0.05, seed)
    forgetful = make_clock(ppm, profile, 0.05, seed)
    t_forget = simtime.seconds(forget_s, "floor")
    for clk in (kept, forgetful):
        clk.cycles_at(t_forget + simtime.seconds(120))  # the same segments exist in both
    forgetful.forget_before(t_forget)
    start = forgetful.forgotten_before_ps
    assert start <= t_forget < start + forgetful.segment_ps
    for dt_s in later_s:
        t = start + simtime.seconds(dt_s, "floor")
        n = kept.cycles_at(t)
        assert forgetful.cycles_at(t) == n
        assert forgetful.time_of_cycle(n + 1) == kept.time_of_cycle(n + 1)
        assert forgetful.phase_at(t) == kept.phase_at(t)
        assert forgetful.relative_error_at(t) == kept.relative_error_at(t)
    if start > 0:
        with pytest.raises(ClockRangeError, match="forgotten"):
            forgetful.cycles_at(start - 1)
        with pytest.raises(ClockRangeError, match="forgotten"):
            forgetful.time_of_cycle(kept.cycles_at(start - 1))
        with pytest.raises(ClockRangeError, match="forgotten"):
            forgetful.relative_error_at(start - 1)
    # after forgetting, conversions back into the kept part bisect correctly
    assert forgetful.time_of_cycle(kept.cycles_at(start) + 1) == kept.time_of_cycle(kept.cycles_at(start) + 1)


def test_offset_and_temperature_change_the_rate_as_modelled():
    clk = QuartzClock("c", 12_000_000, offset_ppm=50)
    assert clk.cycles_at(simtime.seconds(100)) == 12_000_000 * 100 + 60_000
    hot = QuartzClock("h", 12_000_000, cut=CrystalCut("tuning-fork"), temperature=TemperatureProfile(35.0))
    # -0.034 ppm/C^2 x (10 C)^2 = -3.4 ppm
    assert abs(hot.cycles_at(simtime.seconds(1000)) - 12_000_000 * 1000 * (1 - 3.4e-6)) <= 1


def test_pll_and_divider_follow_the_crystal():
    xtal = QuartzClock("x", 12_000_000, offset_ppm=-20)
    cclk = xtal.derive("cclk", mul=5)
    pclk = cclk.derive("pclk", div=4)
    t = simtime.seconds(10)
    assert cclk.cycles_at(t) == (xtal.phase_at(t) * 5) // xtal.unit
    assert pclk.cycles_at(t) == (xtal.phase_at(t) * 5 // 4) // xtal.unit
    assert abs(cclk.cycles_at(t) - 60_000_000 * 10 * (1 - 20e-6)) <= 1
    for n in (1, 7, 123_456_789):
        assert cclk.cycles_at(cclk.time_of_cycle(n)) == n
        assert cclk.cycles_at(cclk.time_of_cycle(n) - 1) == n - 1
    assert cclk.nominal_hz == 60_000_000 and pclk.nominal_hz == 15_000_000


def test_a_day_of_cycles_has_no_accumulated_rounding():
    clk = QuartzClock("c", 11_059_200)
    day = simtime.seconds(86_400)
    assert clk.cycles_at(day) == 11_059_200 * 86_400
    assert clk.time_of_cycle(11_059_200 * 86_400) == day


def test_every_conversion_refuses_a_negative_or_forgotten_time_naming_that_time() -> None:
    clk = QuartzClock("x", 11_059_200, offset_ppm=30)
    seg = clk.segment_ps
    clk.phase_at(5 * seg)
    clk.forget_before(3 * seg)
    t_old = 2 * seg + 7
    for convert in (clk.phase_at, clk.segment_at, clk.relative_error_at, clk.frequency_hz_at, clk.cycles_at):
        with pytest.raises(ClockRangeError, match=f"time {t_old} ps lies before {3 * seg} ps"):
            convert(t_old)
        with pytest.raises(ClockRangeError, match=r"time before 0 \(-1 ps\)"):
            convert(-1)
    P, R, T, P_next = clk.segment_at(3 * seg + 1)  # the oldest segment still held
    assert T == 3 * seg and P == clk.phase_at(T) and P_next == clk.phase_at(T + seg) and R > 0

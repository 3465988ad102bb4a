"""CPU timing: entry latency, a busy CPU delays what comes next, batches equal single calls, timer wrap."""

from __future__ import annotations

from fractions import Fraction

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_model.mcu import CaptureTimer, Cpu
from emulator.sim.clock import CrystalCut, QuartzClock, TemperatureProfile
from emulator.sim.time import PS_PER_S


def cpu(kind: str = "cclk") -> Cpu:
    if kind == "cclk":  # the LPC2148's PLL output
        clock = QuartzClock("x", 12_000_000, offset_ppm=-30).derive("cclk", mul=5)
    elif kind == "crystal":  # straight on a crystal whose frequency moves every segment
        clock = QuartzClock("x", 11_059_200, offset_ppm=40, temperature=TemperatureProfile([(0.0, -20.0), (9.0, 70.0)]),
                            cut=CrystalCut("at-cut", cut_angle_error_deg=0.1))
    else:  # the 8051's machine cycle: a divider
        clock = QuartzClock("x", 11_059_200, offset_ppm=-70).derive("machine", div=12)
    return Cpu("nav", clock, irq_entry_cycles=20, fiq_entry_cycles=12)


def test_entry_latency_on_a_free_cpu_is_the_entry_cycles_plus_the_edge_wait():
    c = cpu()
    t = 1_000_000_007
    start, end = c.interrupt(t, 100, "h")
    f = 60e6 * (1 - 30e-6)
    assert 20 / f * 1e12 <= start - t < 21 / f * 1e12 + 1
    assert end - start == pytest.approx(100 / f * 1e12, abs=2)


def test_a_busy_cpu_delays_the_next_handler_but_not_a_fiq():
    c = cpu()
    s1, e1 = c.interrupt(10**9, 6000, "long")  # 100 us
    s2, _ = c.interrupt(10**9 + 10**6, 10, "next")
    assert s2 >= e1  # waited for the first handler (no nesting among IRQs)
    s3, _ = c.interrupt(10**9 + 2 * 10**6, 10, "pps", fiq=True)
    assert s3 < e1  # the FIQ preempts
    assert c.max_latency_ps >= e1 - (10**9 + 10**6)


def test_load_percent_counts_handler_cycles():
    c = cpu()
    for k in range(100):
        c.interrupt(k * 10**10, 580, "h")  # 580 + 20 entry cycles every 10 ms
    assert c.load_percent(PS_PER_S) == pytest.approx(100 * 100 * 600 / (60e6 * (1 - 30e-6)), rel=1e-3)



@pytest.mark.parametrize("kind", ["cclk", "crystal", "machine"])
def test_a_handler_held_for_its_bit_banged_work_books_it_and_delays_the_next_request(kind):
    c = cpu(kind)
    start, end = c.interrupt(10**9, 30, "serial")  # 30 cycles of its own
    t_done = c.after_cycles(start, 64)  # then it has bit-banged 16 bits at 4 cycles each
    before = c.busy_cycles
    assert c.hold_until(start, t_done, "serial") == 64 - 30  # the 30 are booked already
    assert c.busy_cycles - before == 34
    assert c.handlers["serial"].cycles == 64 and c.handlers["serial"].calls == 1
    assert c.busy_until_ps == t_done
    # a request in the middle of the work waits for its end, then pays its own entry
    s2, _ = c.interrupt((start + t_done) // 2, 10, "rx")
    assert s2 == c.clock.time_of_cycle(c.edge_at_or_after(t_done) + 20)
    # holding to an instant already booked books nothing
    assert c.hold_until(start, end, "serial") == 0

@settings(max_examples=40)
@given(
    gaps=st.lists(st.integers(min_value=0, max_value=300_000_000), min_size=1, max_size=30),
    pre=st.lists(st.tuples(st.integers(0, 5_000_000_000), st.integers(1, 20_000)), max_size=5),
    kind=st.sampled_from(["cclk", "crystal", "machine"]),
    task=st.one_of(st.none(), st.tuples(st.integers(0, 3_000_000_000), st.integers(1, 200_000))),
)
def test_interrupt_many_equals_one_call_per_request(gaps, pre, kind, task):
    a, b = cpu(kind), cpu(kind)
    for t, cyc in sorted(pre):
        a.interrupt(t, cyc, "pre")
        b.interrupt(t, cyc, "pre")
    if task is not None:  # background work that the handlers then interrupt
        a.task(task[0], task[1], "bg")
        b.task(task[0], task[1], "bg")
    times, t = [], 1_000_000
    for g in gaps:
        t += g
        times.append(t)
    singles = [a.interrupt(x, 145, "rx")[0] for x in times]
    assert b.interrupt_many(times, 145, "rx") == singles
    assert (a.busy_cycles, a.max_latency_ps, a.busy_until_ps) == (b.busy_cycles, b.max_latency_ps, b.busy_until_ps)
    assert a.task_busy_until_ps == b.task_busy_until_ps
    assert a._irq_busy == b._irq_busy  # the handlers' intervals, which later requests see
    assert a.handlers == b.handlers


def test_capture_timer_wraps_every_71_6_s_at_60_mhz_and_unwraps():
    pclk = QuartzClock("x", 12_000_000).derive("pclk", mul=5)
    timer = CaptureTimer(pclk)
    wrap_s = 2**32 / 60e6
    assert wrap_s == pytest.approx(71.58, abs=0.01)
    before = timer.capture(0, int(71 * PS_PER_S))
    after = timer.capture(0, int(72 * PS_PER_S))
    assert after < before  # the register wrapped
    assert (after - before) % 2**32 == 60_000_000
    assert timer.ticks_at(int(72 * PS_PER_S)) == 72 * 60_000_000

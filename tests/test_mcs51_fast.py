"""The compiled MCS-51 fast loop (emulator/hw/mcs51/_fast.c) against the pure-Python one.

The pure-Python loop is the reference (the ISA, ucsim and property tests run on both through
``conftest.mcs51_backend``). Here the two run side by side on the same arbitrary programs,
pin activity and serial input, with the board callbacks recording what they see, and every
observable must be equal: each run's status and cycle, PC, instruction count, internal RAM,
the SFRs, XRAM, the stack's high-water mark, a fault's kind, PC, cycle and text, and the
sequence of port-write and serial-transmit callbacks with their cycles. Then whole runs of the
bundled inertial firmware: summary.json and every series byte for byte, in-process compiled
against ``INSFIL_PURE=1`` in a child process.
"""

from __future__ import annotations

import os

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from emulator.hw.mcs51 import Mcs51, Mcs51Fault, ops
from emulator.hw.mcs51 import core as core_mod
from run_support import assert_compiled_and_pure_runs_agree

needs_fast = pytest.mark.skipif(not core_mod.compiled_loop_available(),
                                reason="the compiled MCS-51 loop is not built (INSFIL_PURE set, or no C compiler)")

DEFINED = [op for op in range(256) if op != 0xA5]
# SFRs with side effects and the ports: operands drawn from these make the programs reach
# every Python callout of the compiled loop (timers, serial, IE/IP, PCON, ports, PSW)
SFRS = [0x80, 0x81, 0x82, 0x83, 0x87, 0x88, 0x89, 0x8A, 0x8B, 0x8C, 0x8D, 0x90, 0x98, 0x99, 0xA0,
        0xA8, 0xB0, 0xB8, 0xC8, 0xCA, 0xCB, 0xCC, 0xCD, 0xD0, 0xE0, 0xF0]


@st.composite
def programs(draw):
    n = draw(st.integers(1, 80))
    out = bytearray()
    operand = st.one_of(st.integers(0, 255), st.sampled_from(SFRS), st.integers(0x80, 0xB7))
    for _ in range(n):
        op = draw(st.sampled_from(DEFINED))
        out.append(op)
        out += bytes(draw(st.lists(operand, min_size=ops.LENGTH[op] - 1, max_size=ops.LENGTH[op] - 1)))
    return bytes(out)


def _observe(compiled: bool, segs, xram, pins, rx, watch, limits, breakpoints):
    log: list = []
    c = Mcs51(xram_size=xram, compiled=compiled, stack_top=0xEF,
              on_port_write=lambda port, v, cyc: log.append(("port", port, v, cyc)),
              on_serial_tx=lambda byte, t, start, bit: log.append(("tx", byte, t, start, bit)))
    assert c.compiled is compiled
    for port, mask in watch:
        c.watch_port(port, mask)
    c.load(segs)
    for a in breakpoints:
        c.add_breakpoint(a)
    for port, bit, level, t in pins:
        c.set_pin(port, bit, level, t)
    for byte, t in rx:
        c.deliver_serial(byte, t)
    states = []
    try:
        for limit in limits:
            r = c.run(limit)
            states.append((r.status, r.cycle, r.next_event_in))
            if r.status == "breakpoint":
                c.remove_breakpoint(c.pc)
    except Mcs51Fault as e:
        states.append(("fault", e.kind, e.pc, e.cycle, str(e)))
    states.append((c.pc, c.cycle, c.read_iram(), c.sfr_snapshot(), c.read_xram(), c.stats()))
    return states, log


@needs_fast
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(prog=programs(), xram=st.sampled_from([0, 256]),
       pins=st.lists(st.tuples(st.integers(0, 3), st.integers(0, 7), st.booleans(), st.integers(0, 6000)),
                     max_size=10),
       rx=st.lists(st.tuples(st.integers(0, 255), st.integers(0, 6000)), max_size=4),
       watch=st.lists(st.tuples(st.integers(0, 3), st.integers(0, 255)), max_size=3),
       org=st.sampled_from([0, 0x100]),
       bps=st.lists(st.integers(0, 0x140), max_size=2))
def test_compiled_and_pure_loops_agree_on_arbitrary_programs(prog, xram, pins, rx, watch, org, bps):
    segs = [(org, prog)] if org == 0 else [(0, bytes([0x02, 0x01, 0x00])), (org, prog)]
    limits = (700, 2500, 9000)
    pure = _observe(False, segs, xram, pins, rx, watch, limits, bps)
    fast = _observe(True, segs, xram, pins, rx, watch, limits, bps)
    assert fast == pure


@needs_fast
def test_the_comparison_sees_a_difference():
    """The observation is fine enough: one flag bit of one instruction differs between two
    programs, and their observations differ (so the equality above can fail)."""
    a = _observe(True, [(0, bytes([0x74, 0x0F, 0x24, 0x01, 0x80, 0xFE]))], 0, [], [], [], (50,), [])
    b = _observe(True, [(0, bytes([0x74, 0x0E, 0x24, 0x01, 0x80, 0xFE]))], 0, [], [], [], (50,), [])
    assert a != b


@needs_fast
def test_busy_loop_is_compiled_and_counts_like_the_reference():
    prog = bytes([0x78, 0x40, 0x74, 0x13, 0x2A, 0xFA, 0x35, 0x30, 0xF6, 0x08, 0xB8, 0x60, 0x02, 0x78, 0x40,
                  0xA4, 0x05, 0x31, 0xE5, 0x31, 0x70, 0xEE, 0x80, 0xEC])
    out = []
    for compiled in (False, True):
        c = Mcs51(compiled=compiled)
        c.load([(0, prog)])
        c.run(200_000)
        out.append((c.pc, c.cycle, c.instructions, c.read_iram(), c.sfr_snapshot()))
    assert out[0] == out[1] and out[0][2] > 50_000


def test_ci_builds_the_compiled_loop():
    """In CI (.ci/run installs gcc and the Python headers) the extension must be built, so
    that the comparisons here run there rather than skip."""
    if os.environ.get("CI") and os.environ.get("INSFIL_PURE", "") in ("", "0"):
        assert core_mod.compiled_loop_available()


def test_compiled_true_without_the_extension_is_a_clear_error(monkeypatch):
    monkeypatch.setattr(core_mod, "_FAST", [None])
    from emulator.hw.mcs51 import Mcs51UsageError
    with pytest.raises(Mcs51UsageError, match="compiled loop is not built"):
        Mcs51(compiled=True)
    assert Mcs51().compiled is False


SCENARIOS = ["stadium_paper", "sync_drift", "link_noise", "urban_tunnel", "cold_start"]


@needs_fast
@pytest.mark.parametrize("name", SCENARIOS)
def test_bundled_runs_are_byte_identical_compiled_and_pure(name, tmp_path):
    assert_compiled_and_pure_runs_agree(tmp_path, name, 8, ["inertial=bundled"])


def test_an_extension_that_is_not_built_is_a_notice_not_an_error(monkeypatch):
    from emulator.hw import native

    monkeypatch.setattr(native, "_NOTICES", {})
    monkeypatch.delenv("INSFIL_PURE", raising=False)
    assert native.load_extension("emulator.hw.no_such_ext", "the test's extension") is None
    (line,) = native.notices()
    assert line.startswith("the test's extension is not built (") and "the Python code ran instead" in line
    monkeypatch.setenv("INSFIL_PURE", "1")
    monkeypatch.setattr(native, "_NOTICES", {})
    assert native.load_extension("emulator.hw.mcs51._fast", "x") is None and native.notices() == []

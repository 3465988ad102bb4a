"""Properties of the MCS-51 core over input spaces (hypothesis).

* any program made of defined opcodes (with random operands), with random pin activity and
  serial input, runs or stops with one of the documented faults, never anything else;
* any byte sequence into the serial port of an echoing firmware never crashes, and every
  byte is either received (and echoed) or counted as an overrun.
"""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from emulator.hw.mcs51 import FAULT_KINDS, Mcs51, Mcs51Fault, ops

# every test here on both fast loops, compiled and pure-Python (conftest.mcs51_backend)
pytestmark = pytest.mark.usefixtures("mcs51_backend")

DEFINED = [op for op in range(256) if op != 0xA5]


@st.composite
def programs(draw):
    n = draw(st.integers(1, 60))
    out = bytearray()
    for _ in range(n):
        op = draw(st.sampled_from(DEFINED))
        out.append(op)
        out += bytes(draw(st.lists(st.integers(0, 255), min_size=ops.LENGTH[op] - 1, max_size=ops.LENGTH[op] - 1)))
    return bytes(out)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(prog=programs(), xram=st.sampled_from([0, 256]), pins=st.lists(
    st.tuples(st.integers(0, 3), st.integers(0, 7), st.booleans(), st.integers(0, 3000)), max_size=8),
    rx=st.lists(st.tuples(st.integers(0, 255), st.integers(0, 3000)), max_size=4),
    org=st.sampled_from([0, 0x100]))
def test_arbitrary_programs_raise_only_documented_faults(prog, xram, pins, rx, org):
    c = Mcs51(xram_size=xram)
    segs = [(org, prog)] if org == 0 else [(0, bytes([0x02, 0x01, 0x00])), (org, prog)]
    c.load(segs)
    for port, bit, level, t in pins:
        c.set_pin(port, bit, level, t)
    for byte, t in rx:
        c.deliver_serial(byte, t)
    last = 0
    try:
        for limit in (500, 1500, 4000):
            r = c.run(limit)
            assert last <= c.cycle <= limit
            last = c.cycle
            assert r.status in ("limit", "wait", "idle", "powerdown", "breakpoint")
            assert 0 <= c.sp <= 0xFF and 0 <= c.pc <= 0xFFFF
    except Mcs51Fault as e:
        assert e.kind in FAULT_KINDS
        assert e.cycle == c.cycle and e.pc == c.pc


ECHO = bytes([
    0x02, 0x01, 0x00,                    # LJMP main
]) + bytes(0x23 - 3) + bytes([
    0x30, 0x98, 0x08,                    # 0023: JNB RI,+8 (to the TI part)
    0xC2, 0x98,                          # CLR RI
    0xE5, 0x99,                          # MOV A,SBUF
    0xF5, 0x99,                          # MOV SBUF,A
    0x05, 0x30,                          # INC 30h (bytes echoed)
    0x30, 0x99, 0x02,                    # JNB TI,+2
    0xC2, 0x99,                          # CLR TI
    0x32,                                # RETI
]) + bytes(0x100 - 0x23 - 17) + bytes([
    0x75, 0x81, 0x60,                    # MOV SP,#60h
    0x75, 0x89, 0x20, 0x75, 0x8D, 0xFF, 0x75, 0x8B, 0xFF,   # T1 mode 2, reload FFh (fast)
    0x75, 0x87, 0x80,                    # SMOD
    0x75, 0x98, 0x50,                    # mode 1, REN
    0x75, 0xA8, 0x90,                    # EA | ES
    0xD2, 0x8E,                          # SETB TR1
    0x80, 0xFE,                          # SJMP $
])


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(frames=st.lists(st.tuples(st.integers(0, 255), st.integers(0, 400), st.integers(0, 1)), max_size=40))
def test_arbitrary_serial_input_never_crashes_and_every_byte_is_accounted_for(frames):
    sent: list[int] = []
    c = Mcs51(on_serial_tx=lambda byte, t, start, bit: sent.append(byte))
    c.load([(0, ECHO)])
    t = 50
    for byte, gap, stop in frames:
        t += gap
        c.deliver_serial(byte, t, stop_bit=stop)
    c.run(t + 5000)
    received = c.read_iram(0x30, 1)[0]
    assert received + c.rx_overruns == len(frames) % 256 or len(frames) >= 256
    assert len(sent) == received


# --------------------------------------------------------------------------- skipping == stepping
BLOCKS = {
    "timer_poll": bytes([0x30, 0x8D, 0xFD, 0xC2, 0x8D]),              # JNB TF0,$ ; CLR TF0
    "pin_poll": bytes([0x20, 0x91, 0xFD]),                            # JB P1.1,$ (board drives P1.1)
    "pin_poll2": bytes([0xE5, 0x90, 0x30, 0xE2, 0xFB]),               # MOV A,P1 ; JNB ACC.2,$-3
    "flag_poll": bytes([0xE5, 0x40, 0x60, 0xFC, 0x75, 0x40, 0x00]),   # MOV A,40h ; JZ $-2 ; 40h = 0
    "delay_r": bytes([0x7E, 0x00, 0xDE, 0xFE]),                       # MOV R6,#n ; DJNZ R6,$
    "delay_d": bytes([0x75, 0x41, 0x00, 0xD5, 0x41, 0xFD]),           # MOV 41h,#n ; DJNZ 41h,$
    "busy": bytes([0x04, 0xA4, 0x05, 0x42, 0x84, 0x00]),              # INC A ; MUL ; INC 42h ; DIV ; NOP
    "idle": bytes([0x43, 0x87, 0x01]),                                # ORL PCON,#1
    "send": bytes([0xC2, 0x99, 0x85, 0x42, 0x99, 0x30, 0x99, 0xFD]),  # CLR TI ; MOV SBUF,42h ; JNB TI,$
}


def skip_firmware(blocks: list[tuple[str, int]]) -> list[tuple[int, bytes]]:
    isr_t0 = bytes([0x05, 0x40, 0x32])                                 # INC 40h ; RETI
    isr_x0 = bytes([0x05, 0x43, 0x32])                                 # INC 43h ; RETI
    init = bytes([0x75, 0x81, 0x60, 0x75, 0x89, 0x22, 0x75, 0x8C, 0x40, 0x75, 0x8D, 0xF4,
                  0x75, 0x98, 0x50, 0xD2, 0x88, 0x75, 0xA8, 0x83, 0x75, 0x88, 0x55])
    body = bytearray()
    for name, n in blocks:
        b = bytearray(BLOCKS[name])
        if name in ("delay_r",):
            b[1] = n
        if name == "delay_d":
            b[2] = n
        body += b
    body += bytes([0x02, 0x01, 0x00 + len(init)])                     # LJMP back to the body
    return [(0, bytes([0x02, 0x01, 0x00])), (0x03, isr_x0), (0x0B, isr_t0), (0x100, init + bytes(body))]


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(blocks=st.lists(st.tuples(st.sampled_from(sorted(BLOCKS)), st.integers(1, 255)), min_size=1, max_size=8),
       pins=st.lists(st.tuples(st.sampled_from([(1, 1), (1, 2), (3, 2)]), st.booleans(), st.integers(0, 20_000)),
                     max_size=12),
       limits=st.lists(st.integers(1, 20_000), min_size=1, max_size=6))
def test_skipping_waits_gives_the_state_of_stepping(blocks, pins, limits):
    img = skip_firmware(blocks)
    cores = []
    for skip in (True, False):
        c = Mcs51(skip_waits=skip)
        c.load(img)
        for (port, bit), level, t in pins:
            c.set_pin(port, bit, level, t)
        cores.append(c)
    for limit in sorted(limits):
        got = []
        for c in cores:
            r = c.run(limit)
            got.append((r.status if r.status != "wait" else "limit", c.pc, c.cycle, c.instructions,
                        c.read_iram(), c.sfr_snapshot(), c.hw_calls, c.idle_cycles))
        assert got[0] == got[1], limit

"""The MCS-51 core against the Intel MCS-51 manual: timing, flags, interrupts, peripherals, faults.

Expected cycle counts and latencies are computed in each test from the manual's rules (its
instruction table, "Interrupt Response Time", the serial port's divide-by-16 counter), not
read back from the core.
"""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from emulator.hw.errors import HardwareError
from emulator.hw.mcs51 import (
    FAULT_KINDS, Mcs51, Mcs51Fault, Mcs51ImageError, Mcs51UsageError, load_binary, load_ihex, parse_ihex,
)
from mcs51_support import Asm, ihex

# every test here on both fast loops, compiled and pure-Python (conftest.mcs51_backend)
pytestmark = pytest.mark.usefixtures("mcs51_backend")

# (bytes, cycles) from the manual's instruction-set table
TABLE = [
    (b"\x00", 1),               # NOP
    (b"\x74\x12", 1),           # MOV A,#data
    (b"\x75\x30\x05", 2),       # MOV direct,#data
    (b"\xa4", 4),               # MUL AB
    (b"\x84", 4),               # DIV AB
    (b"\xa3", 2),               # INC DPTR
    (b"\xe5\x30", 1),           # MOV A,direct
    (b"\x85\x30\x31", 2),       # MOV direct,direct
    (b"\xa8\x30", 2),           # MOV R0,direct
    (b"\x88\x31", 2),           # MOV direct,R0
    (b"\x26", 1),               # ADD A,@R0
    (b"\x43\x30\x01", 2),       # ORL direct,#data
    (b"\x92\x00", 2),           # MOV bit,C
    (b"\xa2\x00", 1),           # MOV C,bit
    (b"\x72\x00", 2),           # ORL C,bit
    (b"\xb2\x00", 1),           # CPL bit
    (b"\xc0\xe0", 2),           # PUSH ACC
    (b"\xd0\xe0", 2),           # POP ACC
    (b"\xc5\x30", 1),           # XCH A,direct
    (b"\xd4", 1),               # DA A
    (b"\x93", 2),               # MOVC A,@A+DPTR
]


def core_with(code: bytes, org: int = 0, **kw) -> Mcs51:
    c = Mcs51(**kw)
    c.load([(org, code)])
    return c


def image(a: Asm) -> list[tuple[int, bytes]]:
    return a.image()


def run_to(c: Mcs51, addr: int, limit: int = 10**6) -> int:
    c.add_breakpoint(addr)
    r = c.run(limit)
    c.remove_breakpoint(addr)
    assert r.status == "breakpoint", r
    return c.cycle


# --------------------------------------------------------------------------- timing
def test_cycles_of_a_sequence_follow_the_manual_table():
    code = b"".join(b for b, _ in TABLE) + b"\x80\xfe"
    want = sum(n for _, n in TABLE)
    c = core_with(code)
    assert run_to(c, len(code) - 2) == want
    assert c.instructions == len(TABLE)


@pytest.mark.parametrize("code,cycles", TABLE)
def test_each_instruction_alone(code, cycles):
    c = core_with(code + b"\x80\xfe")
    assert c.step() is None
    assert (c.cycle, c.pc) == (cycles, len(code))


def test_calls_and_jumps_take_two_cycles():
    a = Asm()
    a.b(0x12, 0x00, 0x10)        # LCALL 0010h      2
    a.b(0x80, 0xFE)              # 0003: SJMP $
    a.org(0x10)
    a.b(0x11, 0x20)              # ACALL 0020h      2
    a.b(0x22)                    # RET              2
    a.org(0x20)
    a.b(0x01, 0x24)              # AJMP 0024h       2
    a.b(0x00, 0x00)
    a.b(0x02, 0x00, 0x28)        # 0024: LJMP 0028h 2
    a.org(0x28)
    a.b(0x22)                    # RET              2
    c = Mcs51()
    c.load(a.image())
    assert run_to(c, 0x0003) == 2 * 6


# --------------------------------------------------------------------------- flags
@pytest.mark.parametrize("a,v,cin,res,cy,ac,ov", [
    (0x7F, 0x01, 0, 0x80, 0, 1, 1),     # positive overflow
    (0x80, 0x80, 0, 0x00, 1, 0, 1),     # negative overflow, carry
    (0xFF, 0x00, 1, 0x00, 1, 1, 0),     # carry in ripples through
    (0x0F, 0x00, 1, 0x10, 0, 1, 0),
    (0x12, 0x34, 0, 0x46, 0, 0, 0),
])
def test_addc_flags(a, v, cin, res, cy, ac, ov):
    c = core_with(bytes([0x75, 0xD0, cin << 7, 0x74, a, 0x34, v, 0x80, 0xFE]))
    for _ in range(3):
        c.step()
    psw = c.psw
    assert (c.a, psw >> 7, (psw >> 6) & 1, (psw >> 2) & 1) == (res, cy, ac, ov)
    assert psw & 1 == bin(res).count("1") & 1          # P is the parity of A


@pytest.mark.parametrize("a,v,cin,res,cy,ac,ov", [
    (0x80, 0x01, 0, 0x7F, 0, 1, 1),     # negative - positive overflows
    (0x00, 0x01, 0, 0xFF, 1, 1, 0),     # borrow
    (0x10, 0x00, 1, 0x0F, 0, 1, 0),     # borrow from the high nibble
    (0x7F, 0xFF, 0, 0x80, 1, 0, 1),     # positive - negative overflows
])
def test_subb_flags(a, v, cin, res, cy, ac, ov):
    c = core_with(bytes([0x75, 0xD0, cin << 7, 0x74, a, 0x94, v, 0x80, 0xFE]))
    for _ in range(3):
        c.step()
    psw = c.psw
    assert (c.a, psw >> 7, (psw >> 6) & 1, (psw >> 2) & 1) == (res, cy, ac, ov)


@pytest.mark.parametrize("x,y,res,cy", [(0x19, 0x28, 0x47, 0), (0x99, 0x01, 0x00, 1), (0x09, 0x09, 0x18, 0),
                                         (0x55, 0x55, 0x10, 1), (0x50, 0x50, 0x00, 1)])
def test_da_after_bcd_addition(x, y, res, cy):
    c = core_with(bytes([0x74, x, 0x24, y, 0xD4, 0x80, 0xFE]))
    for _ in range(3):
        c.step()
    assert (c.a, c.psw >> 7) == (res, cy)


def test_mul_and_div_flags():
    c = core_with(bytes([0x74, 0x50, 0x75, 0xF0, 0xA0, 0xA4, 0x80, 0xFE]))   # 80 * 160 = 12800
    for _ in range(3):
        c.step()
    assert (c.a, c.b, c.psw & 0x84) == (0x00, 0x32, 0x04)                  # OV: product > 255
    c = core_with(bytes([0x75, 0xD0, 0x80, 0x74, 0x37, 0x75, 0xF0, 0x00, 0x84, 0x80, 0xFE]))
    for _ in range(4):
        c.step()
    assert (c.a, c.b, c.psw & 0x84) == (0x37, 0x00, 0x04)                  # /0: OV, CY=0, A,B kept


def test_register_banks_and_upper_ram_is_indirect_only():
    code = bytes([
        0x75, 0xD0, 0x18,        # bank 3
        0x7F, 0xAB,              # MOV R7,#ABh -> 1Fh
        0x78, 0x90,              # MOV R0,#90h
        0x76, 0x5A,              # MOV @R0,#5Ah -> IRAM 90h (not P1)
        0x75, 0x90, 0x0F,        # MOV 90h,#0Fh -> P1 latch
        0x80, 0xFE])
    c = core_with(code)
    run_to(c, len(code) - 2)
    assert c.read_iram(0x1F, 1) == b"\xab" and c.r(7) == 0xAB
    assert c.read_iram(0x90, 1) == b"\x5a"
    assert c.port_latch(1) == 0x0F


# --------------------------------------------------------------------------- ports
def test_port_write_callback_gives_the_end_of_the_writing_instruction():
    seen = []
    code = bytes([0x00, 0xB2, 0x90, 0x75, 0x90, 0x55, 0x80, 0xFE])   # NOP; CPL P1.0; MOV P1,#55h
    c = core_with(code, on_port_write=lambda p, v, t: seen.append((p, v, t)))
    run_to(c, 6)
    assert seen == [(1, 0xFE, 1 + 1), (1, 0x55, 2 + 2)]


def test_rmw_reads_the_latch_other_reads_the_pins():
    code = bytes([
        0xE5, 0x90,              # MOV A,P1      (pins)
        0x43, 0x90, 0x00,        # ORL P1,#0     (latch: stays FFh)
        0x85, 0x90, 0x30,        # MOV 30h,P1    (pins)
        0x85, 0x90, 0x90,        # MOV P1,P1     (reads the pins, writes the latch)
        0x80, 0xFE])
    c = core_with(code)
    c.set_pin(1, 3, 0, 0)                                   # the board pulls P1.3 low
    run_to(c, len(code) - 2)
    assert c.a == 0xF7
    assert c.read_iram(0x30, 1) == b"\xf7"
    assert c.port_latch(1) == 0xF7                          # MOV P1,P1 copied the pins


def test_input_level_is_seen_by_instructions_starting_at_or_after_its_cycle():
    # loop: JNB P1.0,loop (2 cycles) waits for the pin to go high; set it at cycle 101
    code = bytes([0x30, 0x90, 0xFD, 0x80, 0xFE])
    for skip in (True, False):
        c = core_with(code, skip_waits=skip)
        c.set_pin(1, 0, 0, 0)
        c.set_pin(1, 0, 1, 101)
        run_to(c, 3)
        # JNB instances start at 0, 2, ..., the first at or after 101 is at 102 and falls through
        assert c.cycle == 104


# --------------------------------------------------------------------------- interrupts
def timer0_program(main: bytes, isr: bytes = b"\x32", th: int = 0xFF, tl: int = 0xF0) -> list:
    a = Asm()
    a.b(0x02, 0x01, 0x00)
    a.org(0x0B)
    a.b(*isr)
    a.org(0x100)
    a.b(0x75, 0x81, 0x60, 0x75, 0x89, 0x01, 0x75, 0x8C, th, 0x75, 0x8A, tl, 0x75, 0xA8, 0x82)
    a.b(0xD2, 0x8C)              # SETB TR0 (at this instruction's start the timer counts)
    a.b(*main)
    return a.image()


def tr0_cycle() -> int:
    return 2 + 5 * 2             # LJMP and five 2-cycle MOVs before SETB TR0


@pytest.mark.parametrize("filler,ncy", [(b"\x00", 1), (b"\xa3", 2), (b"\xa4", 4)])
def test_timer0_latency_emerges_from_the_instruction_in_progress(filler, ncy):
    """Overflow in cycle c (flag at c + 1); the ISR starts 2 cycles after the first end E >= c + 2."""
    for tl in range(0xF0, 0xF8):
        c = Mcs51()
        c.load(timer0_program(filler * 64, tl=tl))
        t_start = tr0_cycle()
        a_flag = t_start + (0x10000 - (0xFF00 | tl))        # the overflow applies here
        first = t_start + 1                                 # fillers start after SETB TR0
        ends = [first + ncy * k for k in range(1, 64)]
        e = next(x for x in ends if x - 1 >= a_flag)
        assert run_to(c, 0x0B) == e + 2
        lat = c.irq_latency()["TIMER0"]
        assert lat["min"] == lat["max"] == e + 2 - a_flag
        assert 3 <= lat["min"] <= 2 + ncy + 1


def test_latency_is_eight_cycles_when_reti_then_mul_is_in_progress():
    """The manual's worst case: the flag rises as RETI starts, MUL AB follows, then the LCALL."""
    a = Asm()
    a.b(0x02, 0x01, 0x00)
    a.org(0x03)
    a.b(0x80, 0xFE)              # INT0 ISR: SJMP $
    a.org(0x100)
    a.b(0x75, 0x81, 0x30, 0x75, 0x31, 0x00, 0x75, 0x32, 0x02, 0x75, 0x81, 0x32)  # stack -> 0200h
    a.b(0xD2, 0x88, 0x75, 0xA8, 0x81)                                            # IT0; IE = EA|EX0
    a.b(0x00)                    # 0111: NOP
    a.b(0x32)                    # 0112: RETI (returns to 0200h)
    a.org(0x200)
    a.b(0xA4, 0x00, 0x80, 0xFE)  # MUL AB; NOP; SJMP $
    c = Mcs51()
    c.load(a.image())
    s_nop = run_to(c, 0x111)
    c.set_pin(3, 2, 0, s_nop)    # edge sampled in the NOP's cycle -> IE0 at s_nop + 1 = RETI start
    run_to(c, 0x03)
    assert c.irq_latency()["INT0"] == {"count": 1, "min": 8, "mean": 8.0, "max": 8}
    assert c.cycle == s_nop + 1 + 2 + 4 + 2


def test_one_instruction_executes_after_reti_and_after_an_ie_write():
    # TF0 pending with EA=0; SETB EA; INC 30h must execute before the ISR (IE write rule)
    a = Asm()
    a.b(0x02, 0x01, 0x00)
    a.org(0x0B)
    a.b(0x05, 0x31, 0x32)        # ISR: INC 31h ; RETI
    a.org(0x100)
    a.b(0x75, 0x81, 0x60, 0x75, 0x88, 0x20, 0xD2, 0xA9)      # TF0 set by software; ET0
    a.b(0x00, 0x00)
    a.b(0xD2, 0xAF)              # SETB EA
    a.b(0x05, 0x30)              # INC 30h   <- runs before the ISR
    a.b(0x85, 0x30, 0x40)        # MOV 40h,30h
    a.b(0x80, 0xFE)
    c = Mcs51()
    c.load(a.image())
    run_to(c, 0x0B)
    assert c.read_iram(0x30, 1) == b"\x01" and c.read_iram(0x40, 1) == b"\x00"


def test_reti_blocks_for_one_instruction_and_pending_request_of_same_level_waits():
    """INT0 and T0 both pending: INT0 first (polling order); after its RETI one main
    instruction runs before T0 is vectored."""
    a = Asm()
    a.b(0x02, 0x01, 0x00)
    a.org(0x03)
    a.b(0x05, 0x40, 0x32)        # INT0: INC 40h ; RETI
    a.org(0x0B)
    a.b(0xE5, 0x30, 0xF5, 0x41, 0x32)   # T0: MOV A,30h ; MOV 41h,A ; RETI
    a.org(0x100)
    a.b(0x75, 0x81, 0x60, 0x75, 0x88, 0x23)      # TF0 | IE0 by software (IT0: edge mode)
    a.b(0x75, 0xA8, 0x83)        # EA | ET0 | EX0
    a.label("loop")
    a.b(0x05, 0x30, 0x80, 0xFC)  # INC 30h ; SJMP loop
    c = Mcs51()
    c.load(a.image())
    run_to(c, 0x0B)
    assert c.read_iram(0x40, 1) == b"\x01"                # INT0 ran first
    # main ran: one instruction after the IE write (INC 30h), then INT0; after its RETI one
    # more instruction (SJMP, which does not touch 30h) before T0
    c.run(c.cycle + 20)
    assert c.read_iram(0x41, 1) == b"\x01"


def test_high_priority_preempts_low_but_not_the_other_way():
    a = Asm()
    a.b(0x02, 0x01, 0x00)
    a.org(0x03)
    a.b(0xD2, 0x8D, 0x00, 0x00, 0x00, 0x05, 0x40, 0x32)   # INT0 (low): SETB TF0 ... INC 40h ; RETI
    a.org(0x0B)
    a.b(0xE5, 0x40, 0xF5, 0x41, 0x32)                     # T0 (high): 41h = 40h so far ; RETI
    a.org(0x100)
    a.b(0x75, 0x81, 0x60, 0x75, 0xB8, 0x02, 0x75, 0xA8, 0x83, 0x75, 0x88, 0x03)  # PT0; EA|ET0|EX0; IT0|IE0
    a.b(0x00, 0x00, 0x00, 0x80, 0xFE)
    c = Mcs51()
    c.load(a.image())
    c.run(200)
    assert c.read_iram(0x40, 2) == b"\x01\x00"            # T0 ran inside INT0, before its INC
    # now the reverse: T0 low, INT0 high? (INT0 high preempts) -- and low cannot preempt low:
    a2 = Asm()
    a2.b(0x02, 0x01, 0x00)
    a2.org(0x03)
    a2.b(0xD2, 0x8D, 0x00, 0x00, 0x00, 0x05, 0x40, 0x32)
    a2.org(0x0B)
    a2.b(0xE5, 0x40, 0xF5, 0x41, 0x32)
    a2.org(0x100)
    a2.b(0x75, 0x81, 0x60, 0x75, 0xB8, 0x00, 0x75, 0xA8, 0x83, 0x75, 0x88, 0x03)
    a2.b(0x00, 0x00, 0x00, 0x80, 0xFE)
    c = Mcs51()
    c.load(a2.image())
    c.run(200)
    assert c.read_iram(0x40, 2) == b"\x01\x01"            # T0 waited for INT0's RETI


def test_int0_edge_and_level():
    a = Asm()
    a.b(0x02, 0x01, 0x00)
    a.org(0x03)
    a.b(0x05, 0x40, 0x32)        # INC 40h ; RETI
    a.org(0x100)
    a.b(0x75, 0x81, 0x60, 0x75, 0xA8, 0x81)
    a.b(0x80, 0xFE)
    for it0, want in ((1, 1), (0, None)):
        c = Mcs51()
        c.load(a.image())
        if it0:
            c.write_sfr(0x88, 0x01)
        c.set_pin(3, 2, 0, 100)
        c.set_pin(3, 2, 1, 400)
        c.run(1000)
        n = c.read_iram(0x40, 1)[0]
        if want is not None:
            assert n == want                                # one edge, one interrupt
        else:
            assert n > 10                                   # level: again and again while low
        assert c.read_sfr(0x88) & 0x02 == 0                 # edge flag cleared by vectoring


def test_idle_until_interrupt_then_resume():
    # main: ORL PCON,#1 (idle) ; INC 30h ; SJMP $ -- timer 0 wakes it
    main = bytes([0x43, 0x87, 0x01, 0x05, 0x30, 0x80, 0xFE])
    c = Mcs51()
    c.load(timer0_program(main, isr=b"\x05\x31\x32", th=0xFE, tl=0x00))
    r = c.run(1000)
    t_start = tr0_cycle()
    a_flag = t_start + 0x200
    assert c.read_iram(0x30, 2) == b"\x01\x01"
    assert c.irq_latency()["TIMER0"]["min"] == 3            # polled every cycle in idle
    assert c.idle_cycles == a_flag + 1 - (t_start + 1 + 2)  # from the ORL's end to the poll
    assert r.status in ("wait", "limit")


def test_powerdown_stops_for_good():
    c = core_with(bytes([0x75, 0x87, 0x02, 0x00, 0x80, 0xFE]))
    r = c.run(1000)
    assert r.status == "powerdown" and r.next_event_in is None and c.cycle == 2


# --------------------------------------------------------------------------- serial
def serial_program(th1: int, smod: bool) -> bytes:
    return bytes([
        0x75, 0x89, 0x20,            # TMOD: T1 mode 2                 2
        0x75, 0x8D, th1,             # TH1                             2
        0x75, 0x8B, th1,             # TL1 = TH1                       2
        0x75, 0x87, 0x80 if smod else 0x00,   # PCON                   2
        0x75, 0x98, 0x50,            # SCON: mode 1, REN               2
        0xD2, 0x8E,                  # SETB TR1 (counts from here: 10) 1
        0x00, 0x00, 0x00,            # 3 NOPs                          3
        0x75, 0x99, 0x5A,            # MOV SBUF,#5Ah  (s = 14, E = 16) 2
        0x30, 0x99, 0xFD,            # JNB TI,$
        0x80, 0xFE])


@pytest.mark.parametrize("th1,smod", [(0xFD, False), (0xFD, True), (0xF4, False), (0xFF, True)])
def test_serial_tx_start_bit_and_ti_follow_the_divide_by_16_counter(th1, smod):
    sent = []
    for skip in (True, False):
        sent.clear()
        c = core_with(serial_program(th1, smod), on_serial_tx=lambda *a: sent.append(a), skip_waits=skip)
        run_to(c, 26)
        p = 256 - th1                                   # timer 1 overflow period
        d = 16 if smod else 32
        # overflow k (1-based) happens in cycle 10 + k*p - 1 (T1 counts from SETB TR1 at 10)
        cyc = lambda k: 10 + k * p - 1                  # noqa: E731
        g = min(k for k in range(d, 100 * d, d) if cyc(k) >= 16)   # first rollover at/after the write's end
        start = cyc(g) + 1
        ti = cyc(g + 9 * d) + 1
        assert sent == [(0x5A, 16, start, d * p)]
        # JNB TI,$ runs at 16, 18, ...: the first at or after TI falls through, SJMP at +2
        first = next(s for s in range(16, 10**6, 2) if s >= ti)
        assert c.cycle == first + 2


def test_serial_receive_sets_sbuf_rb8_ri_and_drops_on_overrun():
    code = bytes([0x75, 0x98, 0x50, 0x30, 0x98, 0xFD, 0xE5, 0x99, 0xC2, 0x98, 0x80, 0xFE])
    c = core_with(code)
    c.deliver_serial(0xA7, 500, stop_bit=1)
    c.deliver_serial(0x11, 501, stop_bit=1)             # RI still set: lost
    run_to(c, 10)
    assert c.a == 0xA7 and c.read_sfr(0x98) & 0x04      # RB8 = stop bit
    assert c.rx_overruns == 1
    c2 = core_with(bytes([0x80, 0xFE]))                 # REN = 0: ignored
    c2.deliver_serial(0x55, 10)
    c2.run(100)
    assert c2.read_sfr(0x98) & 0x01 == 0 and c2.rx_overruns == 1


# --------------------------------------------------------------------------- timer 2
def test_timer2_auto_reload_period_and_capture():
    # RCAP2 = FF00h: TF2 every 256 cycles; ISR counts; after 10 periods count == 10
    a = Asm()
    a.b(0x02, 0x01, 0x00)
    a.org(0x2B)
    a.b(0xC2, 0xCF, 0x05, 0x30, 0x32)                  # CLR TF2 ; INC 30h ; RETI
    a.org(0x100)
    a.b(0x75, 0x81, 0x60, 0x75, 0xCA, 0x00, 0x75, 0xCB, 0xFF, 0x75, 0xCC, 0x00, 0x75, 0xCD, 0xFF)
    a.b(0x75, 0xA8, 0xA0, 0xD2, 0xCA, 0x80, 0xFE)       # EA|ET2 ; SETB TR2 (at cycle 2 + 6*2)
    c = Mcs51()
    c.load(a.image())
    c.run(14 + 10 * 256 + 3 + 4)                        # the 10th ISR's INC 30h ends by then
    assert c.read_iram(0x30, 1) == b"\x0a"
    lat = c.irq_latency()["TIMER2"]
    assert lat["count"] == 10 and lat["min"] >= 3
    # capture: T2EX falling edge copies TL2/TH2 into RCAP2 and sets EXF2
    c = core_with(bytes([0x75, 0xC8, 0x0D, 0x80, 0xFE]))  # EXEN2 | TR2 | CP/RL2 at cycle 0
    c.set_pin(1, 1, 0, 300)
    c.run(400)
    # TR2 written at 0 counts from 0; the edge sampled in cycle 300 is applied at 301
    assert c.read_sfr(0xCA) | c.read_sfr(0xCB) << 8 == 301
    assert c.read_sfr(0xC8) & 0x40


# --------------------------------------------------------------------------- skipping
def skip_program() -> list:
    """Timer 0 ISR sets a bit flag every 300 cycles; main waits with JNB flag,$, then sends a
    byte and waits with JNB TI,$; a pin the board drives is polled with MOV A,P1 / JNB."""
    a = Asm()
    a.b(0x02, 0x01, 0x00)
    a.org(0x0B)
    a.b(0xD2, 0x00, 0x05, 0x31, 0x32)                   # SETB 20h.0 ; INC 31h ; RETI
    a.org(0x100)
    a.b(0x75, 0x81, 0x60, 0x75, 0x89, 0x22, 0x75, 0x8C, 0x00, 0x75, 0x8D, 0xFD, 0x75, 0x98, 0x50)
    a.b(0x75, 0xA8, 0x82, 0x75, 0x88, 0x50)             # EA|ET0 ; TR0|TR1
    a.label("loop")
    a.b(0x30, 0x00, 0xFD)                               # JNB 20h.0,$
    a.b(0xC2, 0x00, 0xC2, 0x99, 0x85, 0x31, 0x99)       # CLR flag ; CLR TI ; MOV SBUF,31h
    a.b(0x30, 0x99, 0xFD)                               # JNB TI,$
    a.b(0xE5, 0x90, 0x20, 0xE0, 0xFB)                   # MOV A,P1 ; JB ACC.0,$-3 (wait for P1.0 low)
    a.b(0x7D, 0xC8, 0xDD, 0xFE)                         # MOV R5,#200 ; DJNZ R5,$ (delay)
    a.b(0x75, 0x33, 0x96, 0xD5, 0x33, 0xFD)             # MOV 33h,#150 ; DJNZ 33h,$
    a.b(0x05, 0x32, 0x80)
    a.rel("loop")
    return a.image()


def state(c: Mcs51) -> tuple:
    return (c.pc, c.cycle, c.instructions, c.read_iram(), c.sfr_snapshot(), c.hw_calls)


def _skip_cores(n: int = 2) -> list[Mcs51]:
    cores = []
    for skip in (True, False)[:n]:
        c = Mcs51(skip_waits=skip)
        c.load(skip_program())
        for k in range(40):
            c.set_pin(1, 0, k % 2, 1000 * k + 7)        # the board toggles P1.0 every 1000 cycles
        cores.append(c)
    return cores


def test_skipping_gives_the_same_trace_as_stepping():
    cores = _skip_cores()
    for limit in list(range(1000, 40_000, 3_717)) + list(range(40_000, 41_000, 37)):
        states = []
        for c in cores:
            c.run(limit)
            states.append(state(c))
        assert states[0] == states[1], limit
    assert cores[0].wait_skipped_cycles > 20_000 and cores[1].wait_skipped_cycles == 0
    # one long run each to limits inside waits, delays and their edges (a different path
    # through the skipping code than many short runs)
    stepped = _skip_cores()[1]
    for limit in (1236, 1237, 1238, 2013, 5555, 9001, 12_345, 17_777):
        stepped.run(limit)
        skipping = _skip_cores(1)[0]
        skipping.run(limit)
        assert state(skipping) == state(stepped), limit


def test_stop_when_waiting_returns_early_with_the_next_event():
    c = core_with(bytes([0x75, 0x89, 0x01, 0xD2, 0x8C, 0x80, 0xFE]))   # T0 mode 1 from 0 ; SJMP $
    r = c.run(1000, stop_when_waiting=True)               # nothing due before 1000: back at once
    assert r.status == "wait" and r.cycle < 20
    assert r.cycle + r.next_event_in == 2 + 0x10000      # SETB TR0 at 2; TF0 applies 65536 later
    r = c.run(10**6, stop_when_waiting=True)              # TF0 is due: skip to it, then wait for good
    assert r.status == "wait" and 2 + 0x10000 <= r.cycle <= 2 + 0x10000 + 3 * 2 and r.next_event_in is None
    assert c.read_sfr(0x88) & 0x20
    c2 = core_with(bytes([0x80, 0xFE]))
    r = c2.run(10**6, stop_when_waiting=True)
    assert r.status == "wait" and r.next_event_in is None


# --------------------------------------------------------------------------- faults
def test_faults_carry_pc_opcode_cycle_kind():
    cases = [
        (bytes([0x00, 0xA5]), "undefined_opcode", 1, 0xA5),
        (bytes([0x00, 0x02, 0x40, 0x00]), "pc_outside_image", 0x4000, None),
        (bytes([0x75, 0x81, 0xFE, 0xC0, 0xE0, 0xC0, 0xE0]), "stack_overflow", 5, 0xC0),
        (bytes([0x75, 0x81, 0x00, 0xD0, 0xE0]), "stack_underflow", 3, 0xD0),
        (bytes([0x75, 0x99, 0x00]), "unsupported", 0, 0x75),      # SBUF in serial mode 0
    ]
    for code, kind, pc, op in cases:
        c = core_with(code)
        with pytest.raises(Mcs51Fault) as ei:
            c.run(100)
        e = ei.value
        assert (e.kind, e.pc, e.opcode) == (kind, pc, op)
        assert kind in FAULT_KINDS and isinstance(e, RuntimeError) and isinstance(e, HardwareError)
        assert c.pc == pc and e.cycle == c.cycle            # nothing of the faulting instruction ran
    with pytest.raises(Mcs51Fault, match=r"^MCS-51 fault undefined_opcode at PC=0x0001 \(opcode 0xA5\) "
                                        r"at machine cycle 1: 0xA5 is not an MCS-51 instruction$"):
        core_with(bytes([0x00, 0xA5])).run(10)


def test_a_truncated_instruction_at_the_end_of_the_image_is_outside_it():
    c = core_with(bytes([0x00, 0x02, 0x00]))              # LJMP missing its last byte
    with pytest.raises(Mcs51Fault) as ei:
        c.run(10)
    assert ei.value.kind == "pc_outside_image" and ei.value.pc == 1


def test_usage_errors():
    c = core_with(bytes([0x00, 0x00, 0x80, 0xFE]))
    c.run(10)
    with pytest.raises(Mcs51UsageError, match="in the core's past"):
        c.set_pin(1, 0, 0, 3)
    with pytest.raises(Mcs51UsageError, match=r"no pin P4\.0"):
        c.set_pin(4, 0, 0, 100)
    with pytest.raises(Mcs51UsageError):
        c.run("10")
    with pytest.raises(Mcs51UsageError):
        Mcs51(xram_size=-1)


# --------------------------------------------------------------------------- loader
def test_ihex_round_trip_and_errors(tmp_path):
    p = tmp_path / "fw.ihx"
    p.write_text(ihex([(0, b"\x74\x01\x80\xfe"), (0x100, b"\x00")]))
    assert load_ihex(p) == [(0, b"\x74\x01\x80\xfe"), (0x100, b"\x00")]
    bad = p.read_text().splitlines()
    bad[0] = bad[0][:-2] + "00"
    p.write_text("\n".join(bad) + "\n")
    with pytest.raises(Mcs51ImageError, match=r"fw\.ihx:1: checksum 0x00 is wrong"):
        load_ihex(p)
    with pytest.raises(Mcs51ImageError, match=r"x\.ihx:1: unknown record type 0x06"):
        parse_ihex(":00000006FA\n:00000001FF\n", "x.ihx")
    with pytest.raises(Mcs51ImageError, match="no end-of-file record"):
        parse_ihex(":0100000000FF\n", "x.ihx")
    with pytest.raises(Mcs51ImageError, match=r"x\.ihx:2: a record must start with ':'"):
        parse_ihex(":0100000000FF\nhello\n", "x.ihx")
    with pytest.raises(Mcs51ImageError, match="cannot read"):
        load_ihex(tmp_path / "missing.ihx")
    assert isinstance(Mcs51ImageError("x"), ValueError)
    b = tmp_path / "fw.bin"
    b.write_bytes(b"\x80\xfe")
    assert load_binary(b) == [(0, b"\x80\xfe")]


# --------------------------------------------------------------------------- debugger
def test_breakpoints_stop_and_resume():
    c = core_with(bytes([0x04, 0x04, 0x04, 0x80, 0xFD]))   # INC A x3 ; SJMP -3 (to the 3rd INC, at 2)
    c.add_breakpoint(2)
    r = c.run(100)
    assert (r.status, c.pc, c.a, c.instructions) == ("breakpoint", 2, 2, 2)
    r = c.run(100)
    assert (r.status, c.pc, c.a) == ("breakpoint", 2, 3)
    c.remove_breakpoint(2)
    assert c.breakpoints == frozenset()
    c.run(100)
    assert c.a > 3


def test_stack_high_water():
    c = core_with(bytes([0x12, 0x00, 0x05, 0x80, 0xFE, 0xC0, 0xE0, 0xD0, 0xE0, 0x22]))
    c.run(20)
    assert c.stack_max_bytes == 3 and c.sp_high_water == 0x0A and c.sp == 0x07


def test_board_can_answer_a_port_edge_from_the_callback_bit_banged_spi():
    """AD7739-style read: firmware makes SCLK (P1.0) rise, the board puts the next DOUT bit on
    P1.1 at that edge's cycle from inside on_port_write, firmware reads it with MOV C,P1.1."""
    code = bytes([
        0x7F, 0x08,              # MOV R7,#8
        0xC2, 0x90,              # loop: CLR P1.0
        0xD2, 0x90,              # SETB P1.0        (rising edge at its end)
        0xA2, 0x91,              # MOV C,P1.1       (starts at that edge: sees the new bit)
        0x33,                    # RLC A
        0xDF, 0xF7,              # DJNZ R7,loop
        0xF5, 0x30,              # MOV 30h,A
        0x80, 0xFE])
    word = 0b10110010
    bits = [(word >> (7 - i)) & 1 for i in range(8)]
    edges = []
    c = Mcs51()

    def on_port(port, latch, cycle):
        if port == 1 and latch & 1 and bits:
            edges.append(cycle)
            c.set_pin(1, 1, bits.pop(0), cycle)

    c.on_port_write = on_port
    c.load([(0, code)])
    run_to(c, 13)
    assert c.read_iram(0x30, 1)[0] == word
    # SETB ends 1 + 1 + 1 cycles into each 6-cycle iteration that starts at 1 + 6k (MOV R7 = 1)
    assert edges == [1 + 6 * k + 2 for k in range(8)]


_SPI_READ = bytes([
    0x7F, 0x08,              # MOV R7,#8
    0xC2, 0x90,              # loop: CLR P1.0     (SCLK falls at its end: the next DOUT bit)
    0xA2, 0x92,              # MOV C,P1.2         (DOUT)
    0x33,                    # RLC A
    0xD2, 0x90,              # SETB P1.0
    0xDF, 0xF7,              # DJNZ R7,loop
    0xF5, 0x30,              # MOV 30h,A
    0xD2, 0x88,              # SETB IT0           (INT0 on the falling edge)
    0x75, 0xA8, 0x81,        # MOV IE,#81h        (INT0)
    0x80, 0xFE])             # SJMP $             (a wait loop, skipped)


def _spi_read(word: int, *, from_callback: bool) -> tuple:
    """_SPI_READ with DOUT (P1.2) given at each SCLK fall: from inside on_port_write (applied
    at once) or queued ahead at the same cycles (the queue); a late INT0 edge ends it."""
    bits = [(word >> (7 - i)) & 1 for i in range(8)]
    # LJMP (2) and MOV R7 (1), then 6-cycle iterations; CLR ends 1 cycle into each
    falls = [3 + 6 * k + 1 for k in range(8)]
    c = Mcs51()
    got = []

    def on_port(port, latch, cycle):
        if port == 1 and not latch & 1:
            got.append(cycle)
            if from_callback:
                c.set_pin(1, 2, bits[len(got) - 1], cycle)

    c.on_port_write = on_port
    c.load([(0, bytes([0x02, 0x00, 0x40])), (0x03, bytes([0x32])), (0x40, _SPI_READ)])  # LJMP; RETI at INT0
    if not from_callback:
        for k, b in zip(falls, bits):
            c.set_pin(1, 2, b, k)
    c.set_pin(3, 2, 0, 5000)
    r = c.run(6000)
    return (got, c.read_iram(0, 256), c.cycle, c.instructions, c.pc, r.status, c.stats())


@given(st.integers(0, 255))
def test_a_pin_given_from_the_port_callback_is_what_the_queue_gives(word):
    """set_pin from inside on_port_write for the writing instruction's end is applied at once
    (the fast loop goes on); the trace, RAM and counters equal those of the same levels
    queued ahead, wait-loop skipping included."""
    direct = _spi_read(word, from_callback=True)
    queued = _spi_read(word, from_callback=False)
    assert direct == queued
    assert direct[1][0x30] == word
    assert direct[0] == [3 + 6 * k + 1 for k in range(8)]
    assert direct[-1]["interrupts_taken"] == 1 and direct[-1]["wait_skipped_cycles"] > 4000


@given(st.lists(st.tuples(st.sampled_from([0xC2, 0xD2, 0xB2, 0x92]), st.integers(0, 3), st.integers(0, 7),
                          st.booleans()), min_size=1, max_size=20))
def test_bit_instructions_on_port_bits_write_the_latch_as_the_manual_says(ops_):
    """CLR/SETB/CPL/MOV bit,C on P0..P3 bits (their own handlers): each reads the latch (not
    the pins, which the board holds low here), writes it, and the board's callback sees every
    change at the end of the instruction (1 cycle; MOV bit,C 2), as computed here by hand."""
    code = bytearray()
    latch = [0xFF] * 4
    expect = []
    t = 0
    for op, port, bit, carry in ops_:
        code += bytes([0xD3 if carry else 0xC3])       # SETB C / CLR C (1 cycle)
        t += 1
        code += bytes([op, 0x80 + 0x10 * port + bit])
        m = 1 << bit
        n = 2 if op == 0x92 else 1
        old = latch[port]
        new = {0xC2: old & ~m & 0xFF, 0xD2: old | m, 0xB2: old ^ m}.get(op, (old | m) if carry else (old & ~m & 0xFF))
        latch[port] = new
        t += n
        if new != old:
            expect.append((port, new, t))
    code += bytes([0x80, 0xFE])
    seen = []
    c = core_with(bytes(code), on_port_write=lambda p, v, k: seen.append((p, v, k)))
    for port in range(4):
        c.set_pin(port, 0, 0, 0)                        # pins low: a read of the pins would differ
    run_to(c, len(code) - 2)
    assert seen == expect
    assert [c.port_latch(p) for p in range(4)] == latch


def test_watch_port_calls_back_only_for_the_watched_bits():
    code = bytes([
        0xC2, 0x91,              # CLR P1.1   (not watched)
        0xC2, 0x90,              # CLR P1.0   (watched: the latch shows P1.1 low too)
        0xD2, 0x91,              # SETB P1.1
        0xD2, 0x90,              # SETB P1.0
        0x75, 0xA0, 0x00,        # MOV P2,#0  (P2 not watched at all)
        0x80, 0xFE])
    seen = []
    c = core_with(code, on_port_write=lambda p, v, t: seen.append((p, v, t)))
    c.watch_port(1, 0x01)
    c.watch_port(2, 0)
    run_to(c, len(code) - 2)
    assert seen == [(1, 0xFC, 2), (1, 0xFF, 4)]
    assert c.port_latch(2) == 0x00
    for bad in ((4, 0xFF), (1, 0x100), (1, -1), (1, True)):
        with pytest.raises(Mcs51UsageError):
            c.watch_port(*bad)


def test_gate_counts_only_while_int0_is_high_and_counter_mode_counts_t0_edges():
    # T0 mode 1 with GATE: runs from SETB TR0 (cycle 2) only while P3.2 is high
    c = core_with(bytes([0x75, 0x89, 0x09, 0xD2, 0x8C, 0x80, 0xFE]))
    c.set_pin(3, 2, 0, 100)
    c.set_pin(3, 2, 1, 300)
    c.run(500)
    assert c.read_sfr(0x8A) | c.read_sfr(0x8C) << 8 == c.cycle - 2 - 200
    # T1 as counter (C/T = 1, mode 1): counts falling edges on P3.5, not machine cycles
    c = core_with(bytes([0x75, 0x89, 0x50, 0xD2, 0x8E, 0x80, 0xFE]))
    for k in range(5):
        c.set_pin(3, 5, 0, 50 + 20 * k)
        c.set_pin(3, 5, 1, 60 + 20 * k)
    c.run(400)
    assert (c.read_sfr(0x8B), c.read_sfr(0x8D)) == (5, 0)


def test_timer2_t2ex_edge_reloads_in_auto_reload_mode():
    # RCAP2 = 1234h; TR2 | EXEN2 at cycle 6 (after three 2-cycle MOVs); edge on P1.1 at 200
    c = core_with(bytes([0x75, 0xCA, 0x34, 0x75, 0xCB, 0x12, 0x75, 0xCC, 0x00, 0x75, 0xC8, 0x0C, 0x80, 0xFE]))
    c.set_pin(1, 1, 0, 200)
    c.run(300)
    # MOV T2CON at 6 starts counting (TH2:TL2 = 0); the edge sampled in cycle 200 reloads
    # RCAP2 at 201 and sets EXF2 (not TF2): TH2:TL2 = 1234h + (cycle - 201)
    assert c.read_sfr(0xCC) | c.read_sfr(0xCD) << 8 == 0x1234 + c.cycle - 201
    assert c.read_sfr(0xC8) & 0x40 and not c.read_sfr(0xC8) & 0x80


def test_serial_mode3_sends_the_ninth_bit_one_bit_time_longer():
    sent = []
    prog = bytearray(serial_program(0xFD, True))
    prog[14] = 0xD8                                     # SCON = mode 3, REN, TB8
    c = core_with(bytes(prog), on_serial_tx=lambda *a: sent.append(a))
    run_to(c, 26)
    (_, _, start, bit), = sent
    ti_mode3 = start + 10 * bit
    first = next(s for s in range(16, 10**6, 2) if s >= ti_mode3)
    assert c.cycle == first + 2


def test_movx_without_xram_reads_ff_and_drops_writes():
    code = bytes([0x90, 0x00, 0x10, 0x74, 0x55, 0xF0, 0xE4, 0xE0, 0x80, 0xFE])  # MOVX @DPTR,A ; CLR A ; MOVX A,@DPTR
    c = core_with(code)
    run_to(c, 8)
    assert c.a == 0xFF
    c = core_with(code, xram_size=256)
    run_to(c, 8)
    assert c.a == 0x55 and c.read_xram(0x10, 1) == b"\x55"


def test_a_breakpoint_inside_a_wait_loop_stops_every_iteration():
    c = core_with(bytes([0xE5, 0x30, 0x60, 0xFC, 0x80, 0xFE]))   # loop: MOV A,30h ; JZ loop
    c.add_breakpoint(0)
    hits = []
    for _ in range(4):
        assert c.run(10**6).status == "breakpoint"
        hits.append(c.cycle)
    assert hits == [3, 6, 9, 12]                        # (run() steps over a breakpoint at PC)


def test_breakpoints_set_before_load_removed_and_set_again_stop_where_they_are():
    c = Mcs51()
    c.add_breakpoint(5)                                  # before any image: kept over the load
    c.load([(0, bytes(10) + b"\x80\xfe")])               # ten NOPs, SJMP $
    assert c.run(100).status == "breakpoint" and (c.pc, c.cycle) == (5, 5)
    c.remove_breakpoint(5)
    c.remove_breakpoint(5)                               # not there: nothing happens
    assert c.breakpoints == frozenset()
    c.add_breakpoint(3)                                  # behind the PC: never reached again
    c.add_breakpoint(8)
    c.add_breakpoint(8)
    assert c.run(100).status == "breakpoint" and c.pc == 8
    c.remove_breakpoint(8)
    assert c.run(100).status == "wait" and c.pc == 10 and c.instructions == 10 + (100 - 10) // 2 - 1 + 1

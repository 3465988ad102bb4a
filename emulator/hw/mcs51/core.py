"""The MCS-51 (8052) core: instructions, interrupts, timers 0/1/2, serial port, ports, idle.

See the package docstring (:mod:`emulator.hw.mcs51`) for the board interface and the timing
conventions; this module holds the machinery.

Implementation in one paragraph: code is predecoded into a table ``prog[address] ->
handler`` (a fault handler where nothing is loaded, a wait-loop variant where a loop only
waits, a trap where a breakpoint is). The fast loop runs handlers while the instruction ends
at or before the horizon ``H`` (the next internal event or the run limit); everything else
-- applying events, polling interrupts, the hardware LCALL, idle, skipping -- is the slow
path, one instruction at a time. ``T[0]`` holds the start cycle of the executing instruction
for the SFR side effects; a handler's direct/bit writes also pass its cycle count so that an
SFR write knows the instruction's end.

The fast loop runs compiled where ``_fast.c`` is built (:func:`compiled_loop_available`):
the C loop executes natively an instruction whose ``prog`` entry is its opcode's generic
handler, calls every other entry (wait loops, traps, faults) and every SFR reader/writer
with side effects exactly as the Python loop does, and keeps ``T`` and ``H`` as it keeps
them. A PC listener (gdb, the VCD trace) runs the Python loop.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass
from typing import Callable, Iterable

from emulator.hw.mcs51 import ops
from emulator.hw.native import load_extension
from emulator.hw.mcs51.errors import Mcs51Error, Mcs51Fault, Mcs51UsageError

__all__ = ["Mcs51", "RunResult", "SOURCES", "VECTORS"]

# SFR addresses (Intel names)
P0, SP, DPL, DPH, PCON, TCON, TMOD, TL0, TL1, TH0, TH1 = 0x80, 0x81, 0x82, 0x83, 0x87, 0x88, 0x89, 0x8A, 0x8B, 0x8C, 0x8D
P1, SCON, SBUF, P2, IE, P3, IP = 0x90, 0x98, 0x99, 0xA0, 0xA8, 0xB0, 0xB8
T2CON, RCAP2L, RCAP2H, TL2, TH2, PSW, ACC, B = 0xC8, 0xCA, 0xCB, 0xCC, 0xCD, 0xD0, 0xE0, 0xF0
PORTS = (P0, P1, P2, P3)

#: interrupt sources in the fixed polling order within a priority level
SOURCES = ("INT0", "TIMER0", "INT1", "TIMER1", "SERIAL", "TIMER2")
VECTORS = (0x0003, 0x000B, 0x0013, 0x001B, 0x0023, 0x002B)
_REQ = ((TCON, 0x02), (TCON, 0x20), (TCON, 0x08), (TCON, 0x80), (SCON, 0x03), (T2CON, 0xC0))
_FLAG_BITS = {TCON: (0x02, 0x08, 0x20, 0x80), SCON: (0x01, 0x02), T2CON: (0x40, 0x80)}
#: CLR bit, SETB bit, CPL bit, MOV bit,C: on a port bit, see Mcs51._port_bit_handler
_PORT_BIT_OPS = frozenset((0xC2, 0xD2, 0xB2, 0x92))
_EV_ORDER = {"in": 0, "x0": 1, "x1": 2, "t2ex": 3, "tf0": 4, "th0": 5, "tf1": 6, "tf2": 7, "ti": 8}
_TIMER_REGS = frozenset({TL0, TL1, TH0, TH1, TL2, TH2})

_FAST: list = []     # [the compiled loop's class or None], decided once a process


def compiled_loop_available() -> bool:
    """True when the compiled fast loop (``_fast.c``) is built and ``INSFIL_PURE`` is not set.

    Where it is not built the pure-Python loop runs (the same instructions, cycles and
    results, slower) and :func:`emulator.hw.native.notices` has a line saying so.
    """
    if not _FAST:
        mod = load_extension("emulator.hw.mcs51._fast", "the MCS-51 core's compiled loop")
        _FAST.append(None if mod is None else mod.FastLoop)
    return _FAST[0] is not None


class _Fault(Mcs51Error):
    """The core's internal signal for a fault, caught by the instruction loop and raised again
    as :class:`Mcs51Fault` with the PC, the opcode and the cycle."""

    def __init__(self, kind: str, detail: str = "") -> None:
        super().__init__(kind)
        self.kind = kind
        self.detail = detail


@dataclass(frozen=True)
class RunResult:
    """What :meth:`Mcs51.run` returns.

    ``status``: ``"limit"`` (the next instruction would end past the limit), ``"wait"`` (in a
    detected wait loop), ``"idle"`` (PCON.IDL), ``"powerdown"`` (PCON.PD) or
    ``"breakpoint"``. ``cycle`` is the core's machine cycle at return. ``next_event_in`` is the
    number of machine cycles from ``cycle`` to the core's own next internal event (timer
    flag, TI, a queued board input), or None when none is scheduled.
    """

    status: str
    cycle: int
    next_event_in: int | None


class Mcs51:
    """An 8052 core. See the package docstring for the interface."""

    def __init__(
        self,
        *,
        xram_size: int = 0,
        stack_top: int = 0xFF,
        on_port_write: Callable[[int, int, int], None] | None = None,
        on_serial_tx: Callable[[int, int, int | None, int | None], None] | None = None,
        skip_waits: bool = True,
        compiled: bool | None = None,
    ) -> None:
        if isinstance(xram_size, bool) or not isinstance(xram_size, int) or not 0 <= xram_size <= 0x10000:
            raise Mcs51UsageError(f"xram_size must be an integer 0..65536, got {xram_size!r}")
        if isinstance(stack_top, bool) or not isinstance(stack_top, int) or not 0x08 <= stack_top <= 0xFF:
            raise Mcs51UsageError(f"stack_top must be an integer 0x08..0xFF, got {stack_top!r}")
        self.stack_top = stack_top
        self.skip_waits = skip_waits
        self.on_port_write = on_port_write
        self.on_serial_tx = on_serial_tx
        self._code = bytearray(b"\xff" * 0x10003)
        self._loaded = bytearray(0x10000)
        self._xram = bytearray(xram_size)
        self._ram = bytearray(256)
        self._sfr = bytearray(256)
        self._T = [0]        # boundary at which the executing instruction ends
        self._H = [-1]       # horizon: the fast loop runs an instruction only if it ends <= H[0]
        self._W = [None]     # set by a wait-loop jump: the loop head
        self._BLK = [0]      # set by RETI and IE/IP writes: no interrupt poll after this one
        self._BP = [None]    # set by a breakpoint trap
        self._sphw = [0x07]
        self._watch = bytearray(b"\xff" * 4)  # latch bits whose change calls on_port_write (watch_port)
        self._breakpoints: set[int] = set()
        self._wait_info: dict[int, tuple[int, int]] = {}
        self._wait_pcs: set[int] = set()
        self._delay_reg: dict[int, Callable[[], int]] = {}
        self._bp_resume = False
        self._pc_listeners: list[Callable[[int, int], None]] = []
        self._ext = bytearray(b"\xff" * 4)   # input pin levels per port (latch AND these is read)
        if compiled and not compiled_loop_available():
            raise Mcs51UsageError("compiled=True, but the compiled loop is not built (or INSFIL_PURE is set)")
        #: the fast loop runs compiled (``_fast.c``) rather than in Python; the results are the same
        self.compiled = compiled_loop_available() if compiled is None else compiled
        self._build()
        self._install_breakpoints()      # nothing loaded yet: every address faults
        self.reset()

    # ------------------------------------------------------------------ construction
    def _build(self) -> None:
        ram, sfr, code, xram = self._ram, self._sfr, self._code, self._xram
        H, sphw = self._H, self._sphw
        srd: list = [None] * 256
        swr: list = [None] * 256
        self._srd, self._swr = srd, swr
        top = self.stack_top
        xsize = len(xram)

        def rd(a: int) -> int:
            if a < 0x80:
                return ram[a]
            f = srd[a]
            return sfr[a] if f is None else f(False)

        def rdl(a: int) -> int:  # read-modify-write reads: ports give their latch
            if a < 0x80:
                return ram[a]
            f = srd[a]
            return sfr[a] if f is None else f(True)

        def wr(n: int, a: int, v: int) -> None:
            if a < 0x80:
                ram[a] = v
                return
            f = swr[a]
            if f is None:
                sfr[a] = v
            else:
                f(v, n)

        def brd(b: int) -> int:
            if b < 0x80:
                return (ram[0x20 + (b >> 3)] >> (b & 7)) & 1
            return (rd(b & 0xF8) >> (b & 7)) & 1

        def brdl(b: int) -> int:
            if b < 0x80:
                return (ram[0x20 + (b >> 3)] >> (b & 7)) & 1
            return (rdl(b & 0xF8) >> (b & 7)) & 1

        def bwr(n: int, b: int, v: int) -> None:
            m = 1 << (b & 7)
            if b < 0x80:
                a = 0x20 + (b >> 3)
                ram[a] = (ram[a] | m) if v else (ram[a] & ~m)
                return
            a = b & 0xF8
            x = rdl(a)
            wr(n, a, (x | m) if v else (x & ~m & 0xFF))

        def push(v: int) -> None:
            s = sfr[0x81] + 1
            if s > top:
                raise _Fault("stack_overflow", f"PUSH with SP=0x{s - 1:02X}, stack_top=0x{top:02X}")
            sfr[0x81] = s
            ram[s] = v
            if s > sphw[0]:
                sphw[0] = s

        def call(ret_addr: int) -> None:
            s = sfr[0x81]
            if s + 2 > top:
                raise _Fault("stack_overflow", f"call with SP=0x{s:02X}, stack_top=0x{top:02X}")
            ram[s + 1] = ret_addr & 0xFF
            ram[s + 2] = (ret_addr >> 8) & 0xFF
            sfr[0x81] = s + 2
            if s + 2 > sphw[0]:
                sphw[0] = s + 2

        def pop() -> int:
            s = sfr[0x81]
            if s < 1:
                raise _Fault("stack_underflow", "POP with SP=0x00")
            sfr[0x81] = s - 1
            return ram[s]

        def ret() -> int:
            s = sfr[0x81]
            if s < 2:
                raise _Fault("stack_underflow", f"return with SP=0x{s:02X}")
            sfr[0x81] = s - 2
            return (ram[s] << 8) | ram[s - 1]

        def reti() -> None:
            self._reti()

        def xrd(a: int) -> int:
            return xram[a] if a < xsize else 0xFF

        def xwr(a: int, v: int) -> None:
            if a < xsize:
                xram[a] = v

        ns = dict(ram=ram, sfr=sfr, code=code, rd=rd, rdl=rdl, wr=wr, brd=brd, brdl=brdl, bwr=bwr,
                  push=push, pop=pop, call=call, ret=ret, reti=reti, xrd=xrd, xwr=xwr)
        self._ns = ns
        self._ops = ops.build_handlers(ns)
        self._rd, self._wr, self._brd = rd, wr, brd

        # SFRs with side effects --------------------------------------------------
        def port_reader(a: int, i: int):
            def f(latch: bool) -> int:
                return sfr[a] if latch else sfr[a] & self._ext[i]
            return f

        for i, a in enumerate(PORTS):
            srd[a] = port_reader(a, i)
            swr[a] = self._port_writer(i, a)
        srd[PSW] = lambda latch: (sfr[PSW] & 0xFE) | (bin(sfr[ACC]).count("1") & 1)
        for a in (TL0, TH0, TL1, TH1):
            srd[a] = (lambda a: (lambda latch: self._r_timer(a)))(a)
            swr[a] = (lambda a: (lambda v, n: self._w_timer(a, v)))(a)
        for a in (TL2, TH2):
            srd[a] = (lambda a: (lambda latch: self._r_timer2(a)))(a)
            swr[a] = (lambda a: (lambda v, n: self._w_timer2(a, v)))(a)
        for a in (RCAP2L, RCAP2H):
            swr[a] = (lambda a: (lambda v, n: self._w_timer2(a, v)))(a)
        swr[TCON] = self._w_tcon
        swr[TMOD] = self._w_tmod
        swr[T2CON] = self._w_t2con
        swr[SCON] = self._w_scon
        swr[SBUF] = self._w_sbuf
        srd[SBUF] = lambda latch: self._sbuf_rx
        swr[IE] = self._w_ie_ip(IE)
        swr[IP] = self._w_ie_ip(IP)
        swr[PCON] = self._w_pcon

        def undefined(pc: int) -> int:
            raise _Fault("undefined_opcode", "0xA5 is not an MCS-51 instruction")

        def outside(pc: int) -> int:
            raise _Fault("pc_outside_image", "no loaded code there")

        def trap(pc: int) -> int:
            self._BP[0] = pc
            H[0] = -1
            return pc

        self._f_undefined, self._f_outside, self._f_trap = undefined, outside, trap
        self._fast = None
        if self.compiled:
            # the C loop over the same memories, handlers and SFR side effects (see _fast.c)
            self._fast = _FAST[0](
                code=code, ram=ram, sfr=sfr, xram=xram, ext=self._ext, watch=self._watch,
                handlers=self._ops, srd=srd, swr=swr, T=self._T, H=H, sphw=sphw,
                reti=self._reti, fault=_Fault, top=top, cycles=bytes(ops.CYCLES))

    # ------------------------------------------------------------------ loading
    def load(self, segments: Iterable[tuple[int, bytes]]) -> None:
        """Put ``(address, data)`` segments into code memory (see :mod:`.image`), then reset."""
        for addr, data in segments:
            if addr < 0 or addr + len(data) > 0x10000:
                raise Mcs51UsageError(f"segment 0x{addr:X}+{len(data)} lies outside the 64 KiB code space")
            self._code[addr:addr + len(data)] = data
            self._loaded[addr:addr + len(data)] = b"\x01" * len(data)
        self._predecode()
        self.reset()

    def _predecode(self) -> None:
        code, loaded, handlers = self._code, self._loaded, self._ops
        prog: list = [self._f_outside] * 0x10004
        ncy = [1] * 0x10004
        length, cycles = ops.LENGTH, ops.CYCLES
        self._wait_info = {}
        self._delay_reg: dict[int, Callable[[], int]] = {}
        self._wait_pcs: set[int] = set()
        addrs = []
        i = loaded.find(1)
        while i >= 0:
            j = loaded.find(0, i)
            j = 0x10000 if j < 0 else j
            addrs.extend(range(i, j))
            i = loaded.find(1, j)
        for a in addrs:
            op = code[a]
            n = length[op]
            if a + n > 0x10000 or not all(loaded[a:a + n]):
                continue
            ncy[a] = cycles[op]
            prog[a] = self._f_undefined if op == 0xA5 else handlers[op]
            if op in _PORT_BIT_OPS and (code[a + 1] & 0xF8) in PORTS and self._fast is None:
                # (the compiled loop runs the generic handler's semantics itself)
                prog[a] = self._port_bit_handler(op, code[a + 1])
        for a in addrs:
            if prog[a] is not self._f_outside and prog[a] is not self._f_undefined:
                w = self._wait_handler(a)
                if w is not None:
                    prog[a] = w
        self._prog_real, self._ncy_real = prog, ncy
        self._install_breakpoints()

    def _port_bit_handler(self, op: int, b: int) -> Callable[[int], int]:
        """CLR/SETB/CPL/MOV bit on a port bit: the generic handler's read of the latch and
        write through the port's SFR writer, without the bit helpers in between (the same
        operations in the same order; the ISA tests and ucsim's check both)."""
        sfr = self._sfr
        a, m = b & 0xF8, 1 << (b & 7)
        write = self._swr[a]
        keep = ~m & 0xFF
        if op == 0xC2:                                   # CLR bit
            def h(pc: int) -> int:
                write(sfr[a] & keep, 1)
                return pc + 2
        elif op == 0xD2:                                 # SETB bit
            def h(pc: int) -> int:
                write(sfr[a] | m, 1)
                return pc + 2
        elif op == 0xB2:                                 # CPL bit
            def h(pc: int) -> int:
                write(sfr[a] ^ m, 1)
                return pc + 2
        else:                                            # MOV bit,C (2 cycles)
            def h(pc: int) -> int:
                write((sfr[a] | m) if sfr[0xD0] & 0x80 else (sfr[a] & keep), 2)
                return pc + 2
        return h

    def _wait_handler(self, a: int):
        """A handler for a jump that closes a loop which only waits, or None (see the package doc)."""
        code, W, H, brd, sfr = self._code, self._W, self._H, self._brd, self._sfr
        op = code[a]
        rel = lambda x: (x ^ 0x80) - 0x80  # noqa: E731
        head = None
        if 0xD8 <= op <= 0xDF and code[a + 1] == 0xFE or op == 0xD5 and code[a + 1] < 0x80 and code[a + 2] == 0xFD:
            return self._delay_handler(a)
        cond = None
        if op == 0x80 and code[a + 1] == 0xFE:
            head = a
        elif op == 0x02 and (code[a + 1] << 8 | code[a + 2]) == a:
            head = a
        elif op & 0x1F == 0x01 and ((a + 2) & 0xF800 | (op >> 5) << 8 | code[a + 1]) == a:
            head = a
        elif op in (0x40, 0x50, 0x60, 0x70):
            tgt = (a + 2 + rel(code[a + 1])) & 0xFFFF
            head = a if tgt == a else self._wait_head(tgt, a, op)
            cond = op
        elif op in (0x20, 0x30):
            tgt = (a + 3 + rel(code[a + 2])) & 0xFFFF
            head = a if tgt == a else self._wait_head(tgt, a, op)
            cond = op
        if head is None:
            return None
        if head == a:
            self._wait_info[a] = (ops.CYCLES[op], 1)
        else:
            self._wait_info[head] = (ops.CYCLES[code[head]] + ops.CYCLES[op], 2)
        self._wait_pcs.update((head, a))
        target = head
        if cond is None:
            def w(pc: int) -> int:
                W[0] = target
                H[0] = -1
                return target
        elif cond in (0x20, 0x30):
            bit, want = code[a + 1], 1 if cond == 0x20 else 0

            def w(pc: int) -> int:
                if brd(bit) == want:
                    W[0] = target
                    H[0] = -1
                    return target
                return pc + 3
        else:
            def test(c=cond):
                if c == 0x40:
                    return sfr[0xD0] & 0x80
                if c == 0x50:
                    return not sfr[0xD0] & 0x80
                if c == 0x60:
                    return not sfr[0xE0]
                return sfr[0xE0]

            def w(pc: int) -> int:
                if test():
                    W[0] = target
                    H[0] = -1
                    return target
                return pc + 2
        return w

    def _delay_handler(self, a: int):
        """``DJNZ Rn,$`` / ``DJNZ direct,$`` (direct in RAM): a delay loop, skippable by counting.

        Unlike a wait loop it changes its counter, but only its counter: skipping ``j``
        iterations is subtracting ``j`` and adding ``2 j`` cycles.
        """
        code, W, H, ram, sfr = self._code, self._W, self._H, self._ram, self._sfr
        op = code[a]
        self._wait_info[a] = (2, 1)
        if op == 0xD5:
            d = code[a + 1]
            self._delay_reg[a] = lambda: d

            def w(pc: int) -> int:
                v = (ram[d] - 1) & 0xFF
                ram[d] = v
                if v:
                    W[0] = pc
                    H[0] = -1
                    return pc
                return pc + 3
            return w
        n = op - 0xD8
        self._delay_reg[a] = lambda: (sfr[0xD0] & 0x18) | n

        def w(pc: int) -> int:
            r = (sfr[0xD0] & 0x18) | n
            v = (ram[r] - 1) & 0xFF
            ram[r] = v
            if v:
                W[0] = pc
                H[0] = -1
                return pc
            return pc + 2
        return w

    def _wait_head(self, tgt: int, jmp: int, jop: int) -> int | None:
        """``tgt`` if ``tgt: <read>; jmp: <cond jump back to tgt>`` is a two-instruction wait loop."""
        code = self._code
        if not self._loaded[tgt]:
            return None
        op = code[tgt]
        if tgt + ops.LENGTH[op] != jmp:
            return None
        if jop in (0x60, 0x70, 0x20, 0x30):  # the jump tests A (or a bit): a read into A
            if op == 0xE5 and code[tgt + 1] not in _TIMER_REGS and code[tgt + 1] != ACC:
                return tgt
            if op in (0xE6, 0xE7) or 0xE8 <= op <= 0xEF:
                return tgt
        if jop in (0x40, 0x50) and op == 0xA2 and (code[tgt + 1] & 0xF8) not in _TIMER_REGS:
            return tgt
        return None

    # ------------------------------------------------------------------ reset
    def reset(self) -> None:
        """Hardware reset: SFRs to their reset values, PC = 0, counters and statistics cleared.

        Internal RAM keeps its contents (as on silicon after power-up it would be undefined;
        the core starts it at zero).
        """
        sfr = self._sfr
        sfr[:] = bytes(256)
        for a in PORTS:
            sfr[a] = 0xFF
        sfr[SP] = 0x07
        self.pc = 0
        self.cycle = 0
        self.instructions = 0
        self.idle_cycles = 0
        self.wait_skipped_cycles = 0
        self.hw_calls = 0
        self._ext[:] = b"\xff\xff\xff\xff"
        self._sbuf_rx = 0
        self._idle = False
        self._pd = False
        self._inprog = [False, False]
        self._vector: tuple[int, int] | None = None
        self._flag_t: dict[tuple[int, int], int] = {}
        self._ev: dict[str, tuple[int, object]] = {}
        self._inputs: list = []
        self._in_seq = 0
        self._write_end = -1             # inside on_port_write: the writing instruction's end
        self._tb = [0, 0]
        self._trun = [False, False]
        self._t1_ovf = 0
        self._thb = 0
        self._thrun = False
        self._t2b = 0
        self._t2run = False
        self._tx: tuple[int, int, int] | None = None
        self._latency: dict[str, list] = {}
        self.rx_overruns = 0
        self._ev_count = 0
        self._wait_seen: tuple[int, int] | None = None
        self._sphw[0] = 0x07
        self._W[0] = None
        self._BP[0] = None
        self._BLK[0] = 0
        self._T[0] = 0
        self._H[0] = -1
        self._limit = 0

    # ------------------------------------------------------------------ running
    def run(self, until: int, *, stop_when_waiting: bool = False) -> RunResult:
        """Execute until the next instruction would end past machine cycle ``until``.

        Waiting time (PCON.IDL, a detected wait loop) is skipped up to the next internal
        event. With ``stop_when_waiting`` the call returns as soon as the core waits with no
        internal event before ``until`` (``cycle`` stays where the wait was detected).
        """
        if isinstance(until, bool) or not isinstance(until, int):
            raise Mcs51UsageError(f"run(until=...) takes an integer machine cycle, got {until!r}")
        self._limit = until
        self._write_end = -1
        self._stop_wait = stop_when_waiting
        self._wait_seen = None
        self._bp_resume = self.pc in self._breakpoints
        if self._bp_resume:
            status = self._slow()
            if status is not None:
                return RunResult(status, self.cycle, self.next_event_in())
        prog, ncy = self._prog, self._ncy
        T, H = self._T, self._H
        listeners = self._pc_listeners
        fast = self._fast
        while True:
            self._horizon()
            pc, cyc, k = self.pc, self.cycle, 0
            try:
                if fast is not None and not listeners:
                    try:
                        pc, cyc, k = fast.run(prog, ncy, pc, cyc, self.on_port_write is not None)
                    except BaseException:
                        pc, cyc, k = fast.last()
                        raise
                elif listeners:
                    while True:
                        e = cyc + ncy[pc]
                        if e > H[0]:
                            break
                        T[0] = cyc
                        for fn in listeners:
                            fn(pc, cyc)
                        pc = prog[pc](pc)
                        cyc = e
                        k += 1
                else:
                    while True:
                        e = cyc + ncy[pc]
                        if e > H[0]:
                            break
                        T[0] = cyc
                        pc = prog[pc](pc)
                        cyc = e
                        k += 1
            except _Fault as f:
                self.pc, self.cycle, self.instructions = pc, cyc, self.instructions + k
                raise self._fault(f) from None
            except BaseException:        # e.g. from a board callback: keep the counters coherent
                self.pc, self.cycle, self.instructions = pc, cyc, self.instructions + k
                raise
            self.pc, self.cycle, self.instructions = pc, cyc, self.instructions + k
            status = self._slow()
            if status is not None:
                return RunResult(status, self.cycle, self.next_event_in())

    def step(self) -> RunResult | None:
        """Execute one instruction (or one interrupt LCALL, or one idle wake-up check) exactly.

        Returns None when something executed, else the :class:`RunResult` that stopped it.
        """
        self._limit = 1 << 62
        self._write_end = -1
        self._stop_wait = True
        self._bp_resume = True
        self._W[0] = None
        st = self._slow(single=True)
        self._W[0] = None
        self._horizon()
        return None if st is None else RunResult(st, self.cycle, self.next_event_in())

    def _fault(self, f: _Fault) -> Mcs51Fault:
        op = self._code[self.pc] if self.pc < 0x10000 and self._loaded[self.pc] else None
        return Mcs51Fault(f.kind, self.pc, op, self.cycle, f.detail)

    def _slow(self, single: bool = False) -> str | None:
        """One careful step at the current boundary; a status string stops the run."""
        if self._pd:
            return "powerdown"
        head = self._W[0]
        if head is not None:
            self._W[0] = None
            if self.skip_waits and head == self.pc and not single:
                st = self._skip_wait(head)
                if st is not None:
                    return st
        if self._BP[0] is not None:
            self._BP[0] = None
            self.instructions -= 1          # the trap counted as an instruction
            return "breakpoint"
        limit = self._limit
        if self._vector is not None:
            src, t_req = self._vector
            e = self.cycle + 2
            if e > limit:
                return "limit"
            self._apply_events(e - 1)
            s = self._sfr[SP]
            if s + 2 > self.stack_top:
                raise Mcs51Fault("stack_overflow", self.pc, None, self.cycle,
                                 f"interrupt {SOURCES[src]} LCALL with SP=0x{s:02X}")
            self._ns["call"](self.pc)
            self._vector = None
            self.pc = VECTORS[src]
            self.cycle = e
            self.hw_calls += 1
            rec = self._latency.setdefault(SOURCES[src], [0, 0, None, None])
            lat = e - t_req
            rec[0] += 1
            rec[1] += lat
            rec[2] = lat if rec[2] is None else min(rec[2], lat)
            rec[3] = lat if rec[3] is None else max(rec[3], lat)
            self._poll(e)
            return None
        if self._idle:
            return self._idle_step()
        pc = self.pc
        if pc in self._breakpoints and not self._bp_resume:
            return "breakpoint"
        self._bp_resume = False
        e = self.cycle + self._ncy_real[pc]
        if e > limit:
            return "wait" if pc in self._wait_pcs else "limit"
        BLK = self._BLK
        BLK[0] = 0
        s = self.cycle
        self._apply_events(s)
        self._T[0] = s
        for fn in self._pc_listeners:
            fn(pc, s)
        try:
            npc = self._prog_real[pc](pc)
        except _Fault as f:
            raise self._fault(f) from None
        self.pc = npc
        self.cycle = e
        if self._apply_events(e - 1) and self._W[0] is not None:
            self._W[0] = None        # the loop's condition may have changed after it was tested
        self.instructions += 1
        if self._W[0] is not None and (single or not self.skip_waits):
            self._W[0] = None
        if not BLK[0]:
            self._poll(e)
        return None

    def _skip_wait(self, head: int) -> str | None:
        if self._vector is not None or self._idle or self._takeable():
            return None
        # skip only after one whole iteration of the loop ran with no event applied: then
        # every value it reads is one it read in that iteration
        seen = (head, self._ev_count)
        if self._wait_seen != seen:
            self._wait_seen = seen
            return None
        period, count = self._wait_info[head]
        if self._breakpoints and any(head <= bp < head + 5 for bp in self._breakpoints):
            return None                  # a breakpoint in the loop must stop every iteration
        reg = self._delay_reg.get(head)
        if reg is not None:              # a delay loop: skip all but its last iteration
            a = self._next_event()
            bound = self._limit if a is None else min(a, self._limit)
            r = reg()
            j = min(self._ram[r] - 1, (bound - self.cycle) // 2)
            if j > 0:
                self._ram[r] -= j
                self.cycle += 2 * j
                self.instructions += j
                self.wait_skipped_cycles += 2 * j
            return None
        a = self._next_event()
        bound = self._limit if a is None else min(a, self._limit)
        if self._stop_wait and (a is None or a > self._limit):
            return "wait"
        j = (bound - self.cycle) // period
        if j > 0:
            self.cycle += j * period
            self.instructions += j * count
            self.wait_skipped_cycles += j * period
        return None                      # the rest of an iteration that fits still runs

    def _idle_step(self) -> str | None:
        a = self._next_event()
        limit = self._limit
        if self._takeable():
            e = self.cycle + 1
        elif a is None or a + 1 > limit:
            if not self._stop_wait and limit > self.cycle:
                self.idle_cycles += limit - self.cycle
                self.cycle = limit
            return "idle"
        else:
            e = max(self.cycle + 1, a + 1)
        if e > limit:
            return "idle"
        self._apply_events(e - 1)
        self.idle_cycles += e - self.cycle
        self.cycle = e
        self._poll(e)
        return None

    def _horizon(self) -> None:
        """Set H: the fast loop may run every instruction ending at or before it."""
        if (self._vector is not None or self._idle or self._pd or self._W[0] is not None
                or self._BP[0] is not None or self._takeable()):
            self._H[0] = -1
            return
        a = self._next_event()
        self._H[0] = self._limit if a is None else min(a, self._limit)

    # ------------------------------------------------------------------ interrupts
    def _req_time(self, s: int) -> int | None:
        addr, mask = _REQ[s]
        f = self._sfr[addr] & mask
        if not f:
            return None
        t = None
        for m in _FLAG_BITS[addr]:
            if f & m:
                tm = self._flag_t.get((addr, m), 0)
                t = tm if t is None else min(t, tm)
        return t

    def _candidate(self, e: int | None) -> tuple[int, int, int] | None:
        sfr = self._sfr
        ie = sfr[IE]
        if not ie & 0x80:
            return None
        tcon = sfr[TCON]
        req = (((tcon >> 1) & 0x05) | ((tcon >> 4) & 0x0A) | (0x10 if sfr[SCON] & 0x03 else 0)
               | (0x20 if sfr[T2CON] & 0xC0 else 0)) & ie
        if not req:
            return None
        ip = sfr[IP]
        best = None
        for s in range(6):
            if not req & (1 << s):
                continue
            t = self._req_time(s)
            if t is None or (e is not None and t > e - 1):
                continue
            lvl = (ip >> s) & 1
            if best is None or lvl > best[1]:
                best = (s, lvl, t)
        if best is None:
            return None
        if self._inprog[1] or (self._inprog[0] and best[1] == 0):
            return None
        return best

    def _takeable(self) -> bool:
        return self._candidate(None) is not None

    def _poll(self, e: int) -> None:
        c = self._candidate(e)
        if c is None:
            return
        s, lvl, t = c
        self._inprog[lvl] = True
        sfr = self._sfr
        if s == 0 and sfr[TCON] & 0x01:
            sfr[TCON] &= ~0x02 & 0xFF
        elif s == 2 and sfr[TCON] & 0x04:
            sfr[TCON] &= ~0x08 & 0xFF
        elif s == 1:
            sfr[TCON] &= ~0x20 & 0xFF
            self._t_plan(e)
        elif s == 3:
            sfr[TCON] &= ~0x80 & 0xFF
            self._t_plan(e)
        if self._idle:
            self._idle = False
            sfr[PCON] &= 0xFE
        self._vector = (s, t)
        self._H[0] = -1

    def _reti(self) -> None:
        if self._inprog[1]:
            self._inprog[1] = False
        else:
            self._inprog[0] = False
        self._BLK[0] = 1
        self._H[0] = -1

    def _w_ie_ip(self, a: int):
        sfr, BLK, H = self._sfr, self._BLK, self._H

        def f(v: int, n: int) -> None:
            sfr[a] = v
            BLK[0] = 1
            H[0] = -1
        return f

    def _set_flag(self, addr: int, mask: int, t: int) -> None:
        if not self._sfr[addr] & mask:
            self._sfr[addr] |= mask
            self._flag_t[(addr, mask)] = t
        self._H[0] = -1

    def _note_flags(self, addr: int, old: int, new: int, t: int) -> None:
        for m in _FLAG_BITS[addr]:
            if new & m and not old & m:
                self._flag_t[(addr, m)] = t

    # ------------------------------------------------------------------ events
    def _next_event(self) -> int | None:
        ev = self._ev
        if not ev:
            return None
        return min([tv[0] for tv in ev.values()])

    def next_event_in(self) -> int | None:
        """Machine cycles from now to the core's next internal event, or None."""
        a = self._next_event()
        return None if a is None else max(0, a - self.cycle)

    def _apply_events(self, bound: int) -> int:
        """Apply every event due at or before boundary ``bound``, in time order; return how many."""
        ev = self._ev
        n = 0
        while ev:
            best = None
            bt = bo = 0
            for name, tv in ev.items():
                t = tv[0]
                if t <= bound and (best is None or t < bt or (t == bt and _EV_ORDER[name] < bo)):
                    best, bt, bo = name, t, _EV_ORDER[name]
            if best is None:
                break
            data = ev.pop(best)[1]
            getattr(self, "_ev_" + best)(bt, data)
            n += 1
        self._ev_count += n
        return n

    def _ev_in(self, t: int, data: object) -> None:
        q = self._inputs
        changed: dict[int, int] = {}
        while q and q[0][0] == t:
            _, _, kind, args = heapq.heappop(q)
            if kind == "pin":
                port, bit, level = args
                if port not in changed:
                    changed[port] = self._sfr[PORTS[port]] & self._ext[port]
                m = 1 << bit
                self._ext[port] = (self._ext[port] | m) if level else (self._ext[port] & ~m & 0xFF)
            else:
                self._rx_deliver(t, *args)
        for port, old in changed.items():
            new = self._sfr[PORTS[port]] & self._ext[port]
            if new != old:
                self._pins_changed(port, old, new, t)
        if q:
            self._ev["in"] = (q[0][0], None)

    def _ev_x0(self, t: int, level: object) -> None:
        self._ext_flag(0, t, level)

    def _ev_x1(self, t: int, level: object) -> None:
        self._ext_flag(1, t, level)

    def _ext_flag(self, x: int, t: int, level: object) -> None:
        m = 0x02 if x == 0 else 0x08
        if level is None:                      # an edge
            self._set_flag(TCON, m, t)
        elif level:                            # level mode, pin went high: request withdrawn
            self._sfr[TCON] &= ~m & 0xFF
        else:
            self._set_flag(TCON, m, t)

    def _ev_tf0(self, t: int, data: object) -> None:
        self._set_flag(TCON, 0x20, t)

    def _ev_tf1(self, t: int, data: object) -> None:
        self._set_flag(TCON, 0x80, t)

    def _ev_th0(self, t: int, data: object) -> None:
        self._set_flag(TCON, 0x80, t)

    def _ev_tf2(self, t: int, data: object) -> None:
        self._set_flag(T2CON, 0x80, t)

    def _ev_t2ex(self, t: int, data: object) -> None:
        sfr = self._sfr
        self._t_sync(t)
        if sfr[T2CON] & 0x01:      # capture
            sfr[RCAP2L], sfr[RCAP2H] = sfr[TL2], sfr[TH2]
        else:                      # auto-reload
            sfr[TL2], sfr[TH2] = sfr[RCAP2L], sfr[RCAP2H]
        self._set_flag(T2CON, 0x40, t)
        self._t_plan(t)

    def _ev_ti(self, t: int, data: object) -> None:
        self._tx = None
        self._set_flag(SCON, 0x02, t)

    # ------------------------------------------------------------------ board inputs
    def _queue(self, cycle: int, kind: str, args: tuple) -> None:
        if isinstance(cycle, bool) or not isinstance(cycle, int):
            raise Mcs51UsageError(f"an input time is an integer machine cycle, got {cycle!r}")
        now = max(self.cycle, self._T[0])   # inside a callback: the calling instruction's start
        if cycle < now:
            raise Mcs51UsageError(
                f"input at machine cycle {cycle} is in the core's past (it is at cycle {now})"
            )
        self._in_seq += 1
        heapq.heappush(self._inputs, (cycle, self._in_seq, kind, args))
        self._ev["in"] = (self._inputs[0][0], None)
        if self._H[0] > cycle:
            self._H[0] = cycle

    def set_pin(self, port: int, bit: int, level: int | bool, cycle: int) -> None:
        """Drive input pin P<port>.<bit> to ``level`` from machine-cycle boundary ``cycle`` on.

        The pin reads as ``latch AND level`` (quasi-bidirectional port). Reads by
        instructions whose last cycle is ``>= cycle`` see it; a falling edge on P3.2/P3.3 in
        edge mode sets IE0/IE1 in cycle ``cycle`` (polled in the next). ``cycle`` must not be
        before the core's current cycle.
        """
        if port not in (0, 1, 2, 3) or bit not in range(8):
            raise Mcs51UsageError(f"no pin P{port}.{bit} (ports 0..3, bits 0..7)")
        if cycle == self._write_end and port != 3 and (port, bit) != (1, 1):
            q = self._inputs
            if not q or q[0][0] > cycle:
                # From inside on_port_write, for the end of the writing instruction, on a pin
                # whose change raises no event (not P3, not T2EX): applied now. Every read by
                # an instruction starting at or after ``cycle`` sees it, as it would through
                # the queue, and the fast loop goes on (the queue would stop it for nothing).
                m = 1 << bit
                ext = self._ext
                ext[port] = (ext[port] | m) if level else (ext[port] & ~m & 0xFF)
                self._ev_count += 1          # as the queue counts an applied input
                return
        self._queue(cycle, "pin", (port, bit, 1 if level else 0))

    def deliver_serial(self, byte: int, cycle: int, stop_bit: int = 1) -> None:
        """A frame whose stop bit is sampled at ``cycle`` arrives: SBUF, RB8 and RI are set then.

        Per the manual (modes 1 and 3) the byte is kept only if REN = 1, RI = 0 and
        (SM2 = 0 or the stop/ninth bit = 1); otherwise it is lost (``rx_overruns`` counts it).
        """
        if isinstance(byte, bool) or not isinstance(byte, int) or not 0 <= byte <= 0xFF:
            raise Mcs51UsageError(f"a serial byte is an integer 0..255, got {byte!r}")
        self._queue(cycle, "rx", (byte, 1 if stop_bit else 0))

    def _rx_deliver(self, t: int, byte: int, stop: int) -> None:
        sfr = self._sfr
        scon = sfr[SCON]
        mode = scon >> 6
        if not scon & 0x10 or mode not in (1, 3) or scon & 0x01 or (scon & 0x20 and not stop):
            self.rx_overruns += 1
            return
        self._sbuf_rx = byte
        sfr[SCON] = (scon & ~0x04 & 0xFF) | (0x04 if stop else 0)
        self._set_flag(SCON, 0x01, t)

    def _pins_changed(self, port: int, old: int, new: int, k: int) -> None:
        sfr = self._sfr
        fell = old & ~new
        if port == 3:
            tsync = False
            for x, m in ((0, 0x04), (1, 0x08)):
                if not (old ^ new) & m:
                    continue
                if sfr[TMOD] & (0x08 << (4 * x)):
                    tsync = True
                it = sfr[TCON] & (0x01 if x == 0 else 0x04)
                if it:
                    if fell & m:
                        self._ev[f"x{x}"] = (k + 1, None)
                else:
                    self._ev[f"x{x}"] = (k + 1, 1 if new & m else 0)
            for x, m in ((0, 0x10), (1, 0x20)):
                if fell & m and sfr[TMOD] & (0x04 << (4 * x)):
                    self._t_sync(k)
                    self._t_count_edge(x)
                    tsync = True
            if tsync:
                self._t_plan(k)
        elif port == 1 and fell & 0x02 and sfr[T2CON] & 0x08:
            self._ev["t2ex"] = (k + 1, None)
        else:
            return  # P0, P2, or P1 without a T2EX edge: no event, the horizon stands
        self._H[0] = -1

    def _port_writer(self, i: int, a: int) -> Callable[[int, int], None]:
        """The SFR write of port ``i`` (at address ``a``): latch, pins, the board's callback."""
        sfr, T, watch = self._sfr, self._T, self._watch
        # pins that raise events (see _pins_changed): P3's INT0/1 and T0/T1; P1.1 (T2EX)
        pins_mask = 0xFF if i == 3 else 0x02 if i == 1 else 0

        def write(v: int, n: int) -> None:
            old = sfr[a]
            if old == v:
                return
            e = T[0] + n
            sfr[a] = v
            x = self._ext[i]
            if (old ^ v) & x & pins_mask:
                self._pins_changed(i, old & x, v & x, e)
            cb = self.on_port_write
            if cb is not None and (old ^ v) & watch[i]:
                self._write_end = e
                cb(i, v, e)             # an exception ends the run; run() clears the mark
                self._write_end = -1
        return write

    def watch_port(self, port: int, mask: int) -> None:
        """Call ``on_port_write`` for a write to P<port> only when a latch bit in ``mask``
        changes (default 0xFF: any bit). A board whose chip samples a data pin only at a
        clock edge watches the clock: the callback's latch value carries the data bit."""
        if port not in (0, 1, 2, 3) or isinstance(mask, bool) or not isinstance(mask, int) or not 0 <= mask <= 0xFF:
            raise Mcs51UsageError(f"watch_port takes a port 0..3 and a mask 0..0xFF, got {port!r}, {mask!r}")
        self._watch[port] = mask

    # ------------------------------------------------------------------ timers 0 and 1
    def _t_mode(self, x: int) -> int:
        return (self._sfr[TMOD] >> (4 * x)) & 3

    def _t_sync(self, t: int) -> None:
        """Bring every timer's registers to boundary ``t`` (no flags: those are events)."""
        sfr = self._sfr
        for x in (0, 1):
            n = t - self._tb[x]
            if n <= 0:
                continue
            self._tb[x] = t
            if not self._trun[x]:
                continue
            tla, tha = (TL0, TH0) if x == 0 else (TL1, TH1)
            mode = self._t_mode(x)
            tl, th = sfr[tla], sfr[tha]
            if mode == 1:
                v = (th << 8 | tl) + n
                ovf = v >> 16
                v &= 0xFFFF
                sfr[tla], sfr[tha] = v & 0xFF, v >> 8
            elif mode == 0:
                # 13 bits: TH and the low 5 bits of TL. The manual leaves TL's upper 3 bits
                # undefined; like ucsim they keep their value until the low 5 bits carry, then
                # read 0.
                v = (th << 5 | (tl & 0x1F)) + n
                ovf = v >> 13
                v &= 0x1FFF
                up = tl & 0xE0 if (tl & 0x1F) + n < 32 else 0
                sfr[tla], sfr[tha] = up | (v & 0x1F), v >> 5
            elif mode == 2:
                first = 256 - tl
                if n < first:
                    sfr[tla] = tl + n
                    ovf = 0
                else:
                    m = n - first
                    p = 256 - th
                    ovf = 1 + m // p
                    sfr[tla] = th + m % p
            else:  # mode 3: only timer 0 runs here, TL0 as an 8-bit timer
                v = tl + n
                ovf = v >> 8
                sfr[tla] = v & 0xFF
            if x == 1:
                self._t1_ovf += ovf
        n = t - self._thb
        if n > 0:
            self._thb = t
            if self._thrun:
                sfr[TH0] = (sfr[TH0] + n) & 0xFF
        n = t - self._t2b
        if n > 0:
            self._t2b = t
            if self._t2run:
                v = (sfr[TH2] << 8 | sfr[TL2])
                if sfr[T2CON] & 0x01:
                    v = (v + n) & 0xFFFF
                else:
                    first = 0x10000 - v
                    if n < first:
                        v += n
                    else:
                        r = sfr[RCAP2H] << 8 | sfr[RCAP2L]
                        v = r + (n - first) % (0x10000 - r)
                sfr[TL2], sfr[TH2] = v & 0xFF, v >> 8

    def _t_first(self, x: int) -> tuple[int, int] | None:
        """(increments to the next overflow, period after it) of timer x as it runs now."""
        if not self._trun[x]:
            return None
        sfr = self._sfr
        tla, tha = (TL0, TH0) if x == 0 else (TL1, TH1)
        mode = self._t_mode(x)
        tl, th = sfr[tla], sfr[tha]
        if mode == 1:
            return 0x10000 - (th << 8 | tl), 0x10000
        if mode == 0:
            return 0x2000 - (th << 5 | (tl & 0x1F)), 0x2000
        if mode == 2:
            return 256 - tl, 256 - th
        return 256 - tl, 256

    def _t_plan(self, t: int) -> None:
        """Bring the timers to boundary ``t``, then recompute who runs and their next flag events."""
        self._t_sync(t)
        sfr, ev = self._sfr, self._ev
        tcon, tmod = sfr[TCON], sfr[TMOD]
        pins = sfr[P3] & self._ext[3]
        m0, m1 = tmod & 3, (tmod >> 4) & 3
        g0 = not tmod & 0x08 or pins & 0x04
        g1 = not tmod & 0x80 or pins & 0x08
        self._trun[0] = bool(tcon & 0x10 and g0 and not tmod & 0x04)
        tr1 = True if m0 == 3 else bool(tcon & 0x40)
        self._trun[1] = bool(tr1 and g1 and m1 != 3 and not tmod & 0x40)
        self._thrun = bool(m0 == 3 and tcon & 0x40)
        for name in ("tf0", "tf1", "th0", "tf2"):
            ev.pop(name, None)
        if not tcon & 0x20:
            f = self._t_first(0)
            if f is not None:
                ev["tf0"] = (self._tb[0] + f[0], None)
        if not tcon & 0x80:
            if m0 == 3:
                if self._thrun:
                    ev["th0"] = (self._thb + 256 - sfr[TH0], None)
            else:
                f = self._t_first(1)
                if f is not None:
                    ev["tf1"] = (self._tb[1] + f[0], None)
        t2 = sfr[T2CON]
        self._t2run = bool(t2 & 0x04)
        if self._t2run and not t2 & 0x80:
            v = sfr[TH2] << 8 | sfr[TL2]
            ev["tf2"] = (self._t2b + 0x10000 - v, None)
        self._tx_plan()
        self._H[0] = -1

    def _t_count_edge(self, x: int) -> None:
        """Counter mode: one falling edge on T0/T1 counts one (at the current sync point)."""
        sfr = self._sfr
        tla, tha = (TL0, TH0) if x == 0 else (TL1, TH1)
        mode = self._t_mode(x)
        on = sfr[TCON] & (0x10 if x == 0 else 0x40)
        if not on or (x == 1 and mode == 3):
            return
        tl, th = sfr[tla], sfr[tha]
        ovf = False
        if mode == 1:
            v = (th << 8 | tl) + 1
            ovf = v > 0xFFFF
            v &= 0xFFFF
            sfr[tla], sfr[tha] = v & 0xFF, v >> 8
        elif mode == 0:
            v = (th << 5 | (tl & 0x1F)) + 1
            ovf = v > 0x1FFF
            v &= 0x1FFF
            sfr[tla], sfr[tha] = (tl & 0xE0 if tl & 0x1F != 0x1F else 0) | (v & 0x1F), v >> 5
        elif mode == 2:
            if tl == 0xFF:
                sfr[tla], ovf = th, True
            else:
                sfr[tla] = tl + 1
        else:
            sfr[tla] = (tl + 1) & 0xFF
            ovf = tl == 0xFF
        if ovf:
            if x == 1:
                self._t1_ovf += 1
            if x == 0 or self._t_mode(0) != 3:
                self._set_flag(TCON, 0x20 if x == 0 else 0x80, self._tb[x])

    def _r_timer(self, a: int) -> int:
        self._t_sync(self._T[0])
        return self._sfr[a]

    def _w_timer(self, a: int, v: int) -> None:
        self._t_sync(self._T[0])
        self._sfr[a] = v
        self._t_plan(self._T[0])

    def _w_tcon(self, v: int, n: int) -> None:
        t = self._T[0]
        self._t_sync(t)
        sfr = self._sfr
        old = sfr[TCON]
        pins = sfr[P3] & self._ext[3]
        for itm, iem, pm in ((0x01, 0x02, 0x04), (0x04, 0x08, 0x08)):
            if not v & itm:                    # level mode: IEx is the inverted pin, not writable
                v = (v & ~iem & 0xFF) | (0 if pins & pm or old & itm else old & iem)
        sfr[TCON] = v
        self._note_flags(TCON, old, v, t + n)
        for x, itm, iem, pm in ((0, 0x01, 0x02, 0x04), (1, 0x04, 0x08, 0x08)):
            if old & itm and not v & itm:      # switched to level mode: the flag follows the pin
                pin = sfr[P3] & self._ext[3] & pm
                self._ev[f"x{x}"] = (t + n + 1, 1 if pin else 0)
        self._t_plan(t)

    def _w_tmod(self, v: int, n: int) -> None:
        self._t_sync(self._T[0])
        self._sfr[TMOD] = v
        self._t_plan(self._T[0])

    # ------------------------------------------------------------------ timer 2
    def _r_timer2(self, a: int) -> int:
        self._t_sync(self._T[0])
        return self._sfr[a]

    def _w_timer2(self, a: int, v: int) -> None:
        self._t_sync(self._T[0])
        self._sfr[a] = v
        self._t_plan(self._T[0])

    def _w_t2con(self, v: int, n: int) -> None:
        t = self._T[0]
        if v & 0x30:
            raise _Fault("unsupported", f"T2CON=0x{v:02X}: timer 2 as baud-rate generator (RCLK/TCLK)")
        if v & 0x02:
            raise _Fault("unsupported", f"T2CON=0x{v:02X}: timer 2 as counter (C/T2)")
        self._t_sync(t)
        old = self._sfr[T2CON]
        self._sfr[T2CON] = v
        self._note_flags(T2CON, old, v, t + n)
        self._t_plan(t)

    # ------------------------------------------------------------------ serial port
    def _w_scon(self, v: int, n: int) -> None:
        t = self._T[0] + n
        old = self._sfr[SCON]
        self._sfr[SCON] = v
        self._note_flags(SCON, old, v, t)
        self._H[0] = -1

    def _w_pcon(self, v: int, n: int) -> None:
        t = self._T[0]
        self._t_sync(t)
        self._sfr[PCON] = v
        if v & 0x02:
            self._pd = True
        elif v & 0x01:
            self._idle = True
        self._t_plan(t)

    def _t1_ovf_cycle(self, g: int) -> int | None:
        """The machine cycle in which timer 1's g-th overflow since reset happens (as it runs now)."""
        f = self._t_first(1)
        if f is None:
            return None
        i = g - self._t1_ovf - 1
        if i < 0:
            return None
        return self._tb[1] + f[0] - 1 + i * f[1]

    def _w_sbuf(self, v: int, n: int) -> None:
        t = self._T[0] + n
        sfr = self._sfr
        mode = sfr[SCON] >> 6
        if mode in (0, 2):
            raise _Fault("unsupported", f"SBUF written in serial mode {mode} (modes 1 and 3 are modelled)")
        self._t_sync(t)
        d = 16 if sfr[PCON] & 0x80 else 32
        g = (self._t1_ovf // d + 1) * d
        bits = 9 if mode == 1 else 10
        self._tx = (v, g, g + bits * d)
        c = self._t1_ovf_cycle(g)
        f = self._t_first(1)
        start = None if c is None else c + 1
        bit_cycles = None if f is None or self._t_mode(1) != 2 else d * f[1]
        self._tx_plan()
        self._H[0] = -1
        if self.on_serial_tx is not None:
            self.on_serial_tx(v, t, start, bit_cycles)

    def _tx_plan(self) -> None:
        self._ev.pop("ti", None)
        if self._tx is None:
            return
        c = self._t1_ovf_cycle(self._tx[2])
        if c is not None:
            self._ev["ti"] = (c + 1, None)

    # ------------------------------------------------------------------ observers
    def add_pc_listener(self, fn: Callable[[int, int], None]) -> Callable[[], None]:
        """Call ``fn(pc, cycle)`` before each instruction executes (``cycle``: its first
        machine cycle). Where the core takes a shortcut (a wait loop skipped, a loop run as
        a whole) the shortcut's instruction is reported once; an instruction at a
        breakpoint may be reported twice (the trap, then the resume). For observers (the VCD
        trace's ``inertial_pc_function``): nothing changes in what the core does, the cost is
        theirs (the fast path calls them; without a listener it runs as before). Returns a
        callable that removes the listener."""
        self._pc_listeners.append(fn)

        def remove() -> None:
            if fn in self._pc_listeners:
                self._pc_listeners.remove(fn)

        return remove

    # ------------------------------------------------------------------ breakpoints
    def add_breakpoint(self, addr: int) -> None:
        """Stop :meth:`run` before the instruction at ``addr`` executes (status "breakpoint")."""
        if not isinstance(addr, int) or not 0 <= addr <= 0xFFFF:
            raise Mcs51UsageError(f"a breakpoint address is 0..0xFFFF, got {addr!r}")
        if addr in self._breakpoints:
            return
        self._breakpoints.add(addr)
        if self._prog is self._prog_real:
            if self._prog_bp is None:   # made once per image; kept equal to it off the breakpoints
                self._prog_bp, self._ncy_bp = list(self._prog_real), list(self._ncy_real)
            self._prog, self._ncy = self._prog_bp, self._ncy_bp
        self._prog[addr] = self._f_trap
        self._ncy[addr] = 0

    def remove_breakpoint(self, addr: int) -> None:
        if addr not in self._breakpoints:
            return
        self._breakpoints.discard(addr)
        self._prog[addr] = self._prog_real[addr]
        self._ncy[addr] = self._ncy_real[addr]
        if not self._breakpoints:
            self._prog, self._ncy = self._prog_real, self._ncy_real

    @property
    def breakpoints(self) -> frozenset[int]:
        return frozenset(self._breakpoints)

    def _install_breakpoints(self) -> None:
        """After (pre)decoding: the handlers with the breakpoints' traps over them."""
        if not hasattr(self, "_prog_real"):
            self._prog_real = [self._f_outside] * 0x10004
            self._ncy_real = [1] * 0x10004
        self._prog_bp = self._ncy_bp = None
        self._prog, self._ncy = self._prog_real, self._ncy_real
        bps, self._breakpoints = self._breakpoints, set()
        for a in sorted(bps):
            self.add_breakpoint(a)

    # ------------------------------------------------------------------ debugger access
    def _peek_sync(self) -> None:
        self._t_sync(self.cycle)

    @property
    def a(self) -> int:
        return self._sfr[ACC]

    @property
    def b(self) -> int:
        return self._sfr[B]

    @property
    def psw(self) -> int:
        """PSW with P computed from A (P is always the parity of A)."""
        return (self._sfr[PSW] & 0xFE) | (bin(self._sfr[ACC]).count("1") & 1)

    @property
    def sp(self) -> int:
        return self._sfr[SP]

    @property
    def dptr(self) -> int:
        return self._sfr[DPH] << 8 | self._sfr[DPL]

    def r(self, n: int) -> int:
        """R<n> of the register bank PSW.RS1:RS0 selects."""
        return self._ram[(self._sfr[PSW] & 0x18) | n]

    def set_r(self, n: int, v: int) -> None:
        self._ram[(self._sfr[PSW] & 0x18) | n] = v & 0xFF

    def set_pc(self, pc: int) -> None:
        self.pc = pc & 0xFFFF
        self._H[0] = -1

    def read_code(self, addr: int, n: int = 1) -> bytes:
        return bytes(self._code[addr:addr + n])

    def read_iram(self, addr: int = 0, n: int = 256) -> bytes:
        return bytes(self._ram[addr:addr + n])

    def write_iram(self, addr: int, data: bytes) -> None:
        self._ram[addr:addr + len(data)] = data

    def read_xram(self, addr: int = 0, n: int | None = None) -> bytes:
        n = len(self._xram) - addr if n is None else n
        return bytes(self._xram[addr:addr + n])

    def write_xram(self, addr: int, data: bytes) -> None:
        if addr + len(data) > len(self._xram):
            raise Mcs51UsageError(f"XRAM is {len(self._xram)} bytes; 0x{addr:X}+{len(data)} does not fit")
        self._xram[addr:addr + len(data)] = data

    def read_sfr(self, addr: int) -> int:
        """An SFR as a direct read at the current cycle would see it, without side effects on flags."""
        if not 0x80 <= addr <= 0xFF:
            raise Mcs51UsageError(f"SFR addresses are 0x80..0xFF, got 0x{addr:X}")
        self._peek_sync()
        if addr == PSW:
            return self.psw
        if addr == SBUF:
            return self._sbuf_rx
        if addr in PORTS:
            return self._sfr[addr] & self._ext[PORTS.index(addr)]
        return self._sfr[addr]

    def write_sfr(self, addr: int, v: int) -> None:
        """Write an SFR as an instruction ending at the current cycle would."""
        if not 0x80 <= addr <= 0xFF:
            raise Mcs51UsageError(f"SFR addresses are 0x80..0xFF, got 0x{addr:X}")
        self._T[0] = self.cycle
        try:
            self._wr(0, addr, v & 0xFF)
        except _Fault as f:
            raise self._fault(f) from None
        self._H[0] = -1

    def sfr_snapshot(self) -> bytes:
        """All 128 SFR bytes (0x80..0xFF) as reads would see them now."""
        return bytes(self.read_sfr(a) for a in range(0x80, 0x100))

    def port_latch(self, port: int) -> int:
        return self._sfr[PORTS[port]]

    def port_pins(self, port: int) -> int:
        return self._sfr[PORTS[port]] & self._ext[port]

    # ------------------------------------------------------------------ statistics
    @property
    def idle(self) -> bool:
        return self._idle

    @property
    def sp_high_water(self) -> int:
        return self._sphw[0]

    @property
    def stack_max_bytes(self) -> int:
        """Highest byte the stack wrote, relative to SP's reset value 0x07."""
        return self._sphw[0] - 0x07

    def irq_latency(self) -> dict[str, dict[str, float | int]]:
        """Per source: count, min, mean, max machine cycles from its flag to the first ISR instruction.

        "From its flag" is the boundary after the cycle in which the flag was set (for an
        overflow in cycle c that is c + 1), so the fastest response is 3 cycles (poll cycle
        + the 2-cycle LCALL).
        """
        return {
            name: {"count": n, "min": lo, "mean": tot / n, "max": hi}
            for name, (n, tot, lo, hi) in sorted(self._latency.items())
        }

    def stats(self) -> dict[str, object]:
        return {
            "instructions": self.instructions,
            "machine_cycles": self.cycle,
            "idle_cycles": self.idle_cycles,
            "wait_skipped_cycles": self.wait_skipped_cycles,
            "interrupts_taken": self.hw_calls,
            "irq_latency_machine_cycles": self.irq_latency(),
            "stack_max_bytes": self.stack_max_bytes,
            "rx_overruns": self.rx_overruns,
        }

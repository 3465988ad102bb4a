"""A cycle-exact MCS-51 (8052) core: instructions, interrupts, timers, serial port.

The core is Python; its fast loop (the instructions between two events) also exists
compiled, in ``_fast.c`` (built by ``pip install``), and runs compiled where it is built.
The Python loop is the reference: ``INSFIL_PURE=1`` selects it, and it runs where the
extension is not built (``insfil run`` then says so in one line). Both give the
same instructions, cycles, memories, callbacks and faults; tests/test_mcs51_fast.py checks it
on arbitrary programs and on whole runs. ``Mcs51(compiled=False)`` takes the Python loop
for one core; :attr:`Mcs51.compiled` tells which one a core runs.

The core knows only **machine cycles** (12 oscillator periods each), counted as integers from
reset; the board maps them to picoseconds through its own (drifting) crystal. All times in
this interface are machine-cycle boundaries: "cycle ``t``" is the instant between machine
cycle ``t - 1`` and machine cycle ``t``.

What it models
--------------
* All 255 defined opcodes with the flags of the Intel MCS-51 manual (CY, AC, OV; P is always
  the parity of A), DA A, MUL AB, DIV AB (divide by 0: OV = 1, CY = 0, A and B unchanged, as
  ucsim does), bit addressing of 0x20..0x2F and of the bit-addressable SFRs, register banks,
  the 8052's 256 bytes of internal RAM (0x80..0xFF indirect only; direct 0x80..0xFF are the
  SFRs), the stack in internal RAM, MOVC, and MOVX to ``xram_size`` bytes of external RAM
  (default 0 = none: a MOVX read then gives 0xFF and a write is dropped, as on a board with
  nothing on the bus; addresses at or above ``xram_size`` behave the same). ``MOVX @Ri``
  takes the high address byte from the P2 latch.
* Machine cycles per instruction (1, 2 or 4) from the manual's table; :attr:`Mcs51.cycle`
  and :attr:`Mcs51.instructions` count them (the interrupt LCALL adds 2 cycles and counts
  in :attr:`Mcs51.hw_calls`, not in ``instructions``).
* Interrupts: IE0, TF0, IE1, TF1, RI|TI, TF2|EXF2 (vectors 0x03..0x2B), IE/IP with two
  levels and the fixed polling order, the 2-cycle hardware LCALL, RETI restoring the level,
  no interrupt right after RETI or after an instruction that writes IE or IP. A flag set in
  machine cycle ``c`` is polled in cycle ``c + 1``; it is taken after the instruction whose
  last cycle is the polling cycle, so the latency from the flag to the first instruction of
  the service routine emerges as 3..8 machine cycles (:meth:`Mcs51.irq_latency`).
* Ports P0..P3 (pin = latch AND the level the board drives; read-modify-write instructions
  read the latch, all others the pins), timers 0/1 in modes 0..3 (gate on INT0/INT1,
  counter mode on the T0/T1 pins), timer 2 (auto-reload from RCAP2, capture on T2EX, TF2,
  EXF2), the serial port in modes 1 and 3 clocked by timer-1 overflows /32 or /16
  (PCON.SMOD), INT0/INT1 edge or level, PCON.IDL and PCON.PD. Timers are computed lazily;
  every value a read sees and every flag time are exact.
* Not modelled (raise ``Mcs51Fault(kind="unsupported")`` when selected): serial modes 0 and 2,
  timer 2 as baud-rate generator (RCLK/TCLK) or as counter (C/T2).

Timing conventions (one rule, used everywhere)
----------------------------------------------
An instruction starting at cycle ``s`` and taking ``n`` cycles ends at ``E = s + n``.

* Its reads and writes of memory, SFRs and timer registers act at ``s``; timers then count
  its ``n`` cycles (so ``MOV TL0,#x`` followed by ``MOV A,TL0`` reads ``x + 2``). This is
  what ucsim does, and the timer tests compare with it read for read.
* A port latch it writes appears on the pin at ``E`` (S1P1 after the write at S6P2 of its
  last cycle): ``on_port_write(port, latch, E)``.
* An input level the board sets "at cycle ``k``" is read by instructions starting at
  ``s >= k``; a falling edge on P3.2/P3.3 (edge mode) sets IE0/IE1 in cycle ``k``.
* A flag raised by an overflow in cycle ``c`` is read as set by instructions starting at
  ``s >= c + 1``, and polled by the instruction ending at ``E`` if ``c + 1 <= E - 1``.

Board interface (small on purpose)
----------------------------------
``core = Mcs51(xram_size=0, stack_top=0xFF, on_port_write=None, on_serial_tx=None)``

``core.load(segments)``
    ``segments`` from :func:`load_ihex` (checks every record; errors name file and line) or
    :func:`load_binary`. Only loaded bytes are code: an instruction outside them faults
    (MOVC may read anywhere; bytes nothing was loaded into read 0xFF, like erased ROM).
``core.run(until, stop_when_waiting=False) -> RunResult(status, cycle, next_event_in)``
    Executes until the next instruction would end after cycle ``until``. ``status`` is
    ``"limit"``, ``"wait"`` (in a wait loop), ``"idle"`` (PCON.IDL), ``"powerdown"`` or
    ``"breakpoint"``; ``next_event_in`` is the number of cycles from ``cycle`` to the core's
    own next internal event (a timer flag, TI, a queued input) or None. Waiting is skipped
    in one step up to the next event; with ``stop_when_waiting`` the call returns as soon as
    the core waits with nothing due before ``until`` (without advancing), so a board can
    sleep until min(its own next input, ``next_event_in``).
``on_port_write(port, latch, cycle)``
    called when firmware changes a port latch (port 0..3); the pins show ``latch AND
    driven`` from ``cycle`` (the end of the writing instruction) on.
``core.set_pin(port, bit, level, cycle)``
    the board drives P<port>.<bit> from ``cycle`` on (``cycle >= core.cycle``). Use it for
    AD7739 DOUT/RDY (INT0 on P3.2) etc. It is queued: inputs may be given ahead of time, and
    it may be called from inside ``on_port_write`` (e.g. the next DOUT bit at an SCLK edge's
    cycle: the next instruction sees it). Given from inside ``on_port_write`` for that
    write's cycle, on a pin whose change raises no event (not P3, not P1.1 = T2EX), with no
    earlier input still queued, the level is applied at once instead of queued: the same
    reads and counts, without stopping the fast loop (a test compares the two).
``core.watch_port(port, mask)``
    ``on_port_write`` for P<port> only when a latch bit in ``mask`` changes (default 0xFF);
    the latch value it passes carries the other bits (a chip that samples DIN at SCLK's
    edge needs SCLK watched, not DIN).
``on_serial_tx(byte, write_cycle, start_cycle, bit_cycles)``
    called when firmware writes SBUF; ``write_cycle`` is the end of the writing instruction
    (timer-1 overflows from then on count). ``start_cycle`` is when the start bit begins (S1P1
    after the next rollover of the divide-by-16 counter, per the manual), ``bit_cycles`` the
    bit time (16 or 32 timer-1 overflows) when timer 1 runs in mode 2, else None (None for
    ``start_cycle`` too if timer 1 is stopped: the frame starts when it runs). TI is set at
    the 10th rollover after the write (the beginning of the stop bit); in mode 3 the ninth
    data bit is TB8 (``core.read_sfr(0x98) & 0x08``) and TI comes one bit later.
``core.deliver_serial(byte, cycle, stop_bit=1)``
    a frame whose stop bit is sampled at ``cycle`` arrives: SBUF, RB8 = ``stop_bit`` and RI
    are set at ``cycle`` if REN = 1, RI = 0 and (SM2 = 0 or the stop bit is 1); otherwise
    the byte is lost and ``core.rx_overruns`` counts it.

A board in ten lines (sketch)::

    core = Mcs51(on_port_write=board.port_changed, on_serial_tx=board.frame_started)
    core.load(load_ihex("firmware/images/inertial.ihx"))
    # in the board's event loop, with cyc(t) its crystal's machine cycle at time t:
    core.set_pin(3, 2, 0, cyc(t_rdy))             # AD7739 RDY low -> INT0 edge
    core.deliver_serial(byte, cyc(t_stop_bit))    # a byte from the navigation board
    r = core.run(cyc(t_next_board_event), stop_when_waiting=True)
    # r.status == "wait"/"idle": nothing happens before r.cycle + r.next_event_in unless
    # the board drives an input; a Mcs51Fault is the firmware's error (status "error").

Wait-loop rule (what "skipping" means)
--------------------------------------
Time jumps only when the core cannot change anything before its next event:

* in PCON.IDL, to the next event (the CPU polls interrupts every cycle; an enabled one
  ends idle);
* in a loop that only waits, recognised in the code at load time: a jump to itself
  (``SJMP $``, ``AJMP $``, ``LJMP $``), a conditional jump to itself on a bit, A or C
  (``JB/JNB bit,$``, ``JZ/JNZ $``, ``JC/JNC $``), or two instructions ``MOV A,<direct |
  @Ri | Rn>`` (``MOV C,bit``) followed by ``JZ/JNZ/JB/JNB`` (``JC/JNC``) back to it, where the
  direct address is not a timer count register (those change every cycle);
* in a delay loop ``DJNZ Rn,$`` or ``DJNZ direct,$`` (direct in internal RAM): all but its
  last iteration are skipped by counting (the counter is the only thing it changes), again
  never past the next event.

It skips whole loop iterations, only after one iteration ran with no event applied, only
while no interrupt could be taken, and never past the next event or ``until``: every
skipped iteration would have read the same values and taken the same branch, so registers,
RAM, SFRs, cycle and instruction counts are exactly those of stepping
(``Mcs51(skip_waits=False)`` steps; the tests compare the two).

Checked against ucsim's s51 (tests/test_mcs51_ucsim.py)
------------------------------------------------------
Every opcode with flag-edge operands, timers 0/1 in modes 0..3 and timer 2 (read for read),
and an SDCC-compiled program give the same RAM, SFRs, PC and cycle count as s51 0.6.4. Where
s51 departs from the Intel manual the core follows the manual: s51 vectors an interrupt
whose flag rose in the last cycle of an instruction right after it (latency 2; the manual
says at least 3), and while timer 0 is in mode 3 s51 gates timer 1 with TR1 and lets it set
TF1 (the manual gives both to TH0). Mode 0's undefined upper TL bits follow s51 (kept until
the low five bits carry, then 0).

Faults
------
:class:`Mcs51Fault` (``RuntimeError``, under ``emulator.hw.errors.HardwareError``) with
``kind`` in ``undefined_opcode`` (0xA5), ``pc_outside_image``, ``stack_overflow`` (a push
above ``stack_top``, default 0xFF where SP would wrap), ``stack_underflow``, ``unsupported``;
it carries ``pc``, ``opcode``, ``cycle``. The faulting instruction has not executed.

Debugger access
---------------
``a, b, psw, sp, dptr, pc`` (``set_pc``), ``r(n)``/``set_r`` (current bank),
``read_code``, ``read_iram``/``write_iram``, ``read_sfr``/``write_sfr``, ``read_xram``/
``write_xram``, ``step()``, ``add_breakpoint``/``remove_breakpoint`` (a breakpoint replaces
the handler at its address: no cost anywhere else, none at all when there is none).
Statistics: ``stats()``, ``irq_latency()``, ``stack_max_bytes`` (SP high water above 0x07),
``idle_cycles``, ``wait_skipped_cycles`` (wait and delay loops).
"""

from emulator.hw.mcs51.core import SOURCES, VECTORS, Mcs51, RunResult
from emulator.hw.mcs51.errors import FAULT_KINDS, Mcs51Error, Mcs51Fault, Mcs51ImageError, Mcs51UsageError
from emulator.hw.mcs51.image import load_binary, load_ihex, parse_ihex

__all__ = [
    "Mcs51", "RunResult", "SOURCES", "VECTORS",
    "Mcs51Error", "Mcs51Fault", "Mcs51ImageError", "Mcs51UsageError", "FAULT_KINDS",
    "load_ihex", "load_binary", "parse_ihex",
]

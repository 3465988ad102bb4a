"""Benchmark: MCS-51 core speed, in instructions per wall-clock second.

Run: ``python benchmarks/bench_mcs51.py [--seconds S]``. Three loads, each run for about S
seconds of wall clock:

* ``busy``: a CPU-bound loop of ALU, register, direct-memory and branch instructions (no
  waiting, nothing skippable) -- the figure the issue asks for (target >= 1 M/s);
* ``busy+timer``: the same loop with timer 0 interrupting every 256 machine cycles (a
  4-instruction ISR), so the slow path (events, polls, hardware LCALL) is included;
* ``wait``: ``JNB TI,$``-style waiting on timer 1 with a byte sent every frame, to show the
  effect of wait-loop skipping (simulated machine cycles per wall second).

Each load runs on the compiled fast loop (``_fast.c``, where it is built) and on the
pure-Python reference, one after the other in this run.

A real 8051 at 11.0592 MHz executes at most 0.92 M instructions per second. The figure per
CPU second is printed beside the wall-clock one: on a shared machine the two differ.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from emulator.hw.mcs51 import Mcs51  # noqa: E402
from emulator.hw.mcs51.core import compiled_loop_available  # noqa: E402

BUSY = bytes([
    0x75, 0x81, 0x60,        # MOV SP,#60h
    0x78, 0x40,              # MOV R0,#40h
    # loop:
    0x74, 0x13,              # MOV A,#13h
    0x2A,                    # ADD A,R2
    0xFA,                    # MOV R2,A
    0x35, 0x30,              # ADDC A,30h
    0xF6,                    # MOV @R0,A
    0x08,                    # INC R0
    0xB8, 0x60, 0x02,        # CJNE R0,#60h,+2
    0x78, 0x40,              # MOV R0,#40h
    0x54, 0x7F,              # ANL A,#7Fh
    0xF5, 0x30,              # MOV 30h,A
    0xA4,                    # MUL AB
    0x00,                    # NOP
    0x05, 0x31,              # INC 31h
    0xE5, 0x31,              # MOV A,31h
    0x70, 0xE7,              # JNZ loop
    0x80, 0xE5,              # SJMP loop
])


def _busy(timer: bool, compiled: bool | None = None) -> Mcs51:
    c = Mcs51(compiled=compiled)
    prog = bytearray(0x100 + len(BUSY))
    prog[0:3] = bytes([0x02, 0x01, 0x00])                         # LJMP 100h
    prog[0x0B:0x0B + 7] = bytes([0xC0, 0xE0, 0x05, 0x32, 0xD0, 0xE0, 0x32])  # PUSH ACC; INC 32h; POP ACC; RETI
    setup = bytes([0x75, 0x89, 0x02, 0x75, 0x8C, 0x00, 0x75, 0xA8, 0x82, 0xD2, 0x8C]) if timer else b""
    body = setup + BUSY
    prog = prog[:0x100] + body                                    # (the loop's jumps are relative)
    c.load([(0, bytes(prog))])
    return c


def _wait(compiled: bool | None = None) -> Mcs51:
    c = Mcs51(on_serial_tx=lambda *a: None, compiled=compiled)
    prog = bytearray(0x100)
    prog[0:3] = bytes([0x02, 0x01, 0x00])
    main = bytes([
        0x75, 0x89, 0x20,    # TMOD: T1 mode 2
        0x75, 0x8D, 0xFD,    # TH1 = FDh (9600 Bd at 11.0592 MHz)
        0x75, 0x98, 0x50,    # SCON: mode 1, REN
        0xD2, 0x8E,          # SETB TR1
        # loop:
        0xC2, 0x99,          # CLR TI
        0x05, 0x30,          # INC 30h
        0x85, 0x30, 0x99,    # MOV SBUF,30h
        0x30, 0x99, 0xFD,    # JNB TI,$
        0x80, 0xF4,          # SJMP loop
    ])
    c.load([(0, bytes(prog)), (0x100, main)])
    return c


def measure(core: Mcs51, seconds: float) -> tuple[float, float]:
    chunk = 200_000
    t0, p0 = time.perf_counter(), time.process_time()
    i0, c0 = core.instructions, core.cycle
    while time.perf_counter() - t0 < seconds:
        core.run(core.cycle + chunk)
    dt, dp = time.perf_counter() - t0, time.process_time() - p0
    n = core.instructions - i0
    return n / dt, (core.cycle - c0) / dt, n / dp


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0)
    args = ap.parse_args(argv)
    loops = [True, False] if compiled_loop_available() else [False]
    if len(loops) == 1:
        print("(the compiled loop is not built or INSFIL_PURE is set: the pure-Python loop only)")
    loads = (("busy", lambda c: _busy(False, c)), ("busy+timer", lambda c: _busy(True, c)), ("wait", _wait))
    for name, make in loads:
        for compiled in loops:
            core = make(compiled)
            ips, cps, ips_cpu = measure(core, args.seconds)
            extra = f", interrupts {core.hw_calls}" if core.hw_calls else ""
            label = f"{name} ({'compiled' if compiled else 'pure'})"
            print(f"{label:22s} {ips / 1e6:8.3f} M instructions/s  {cps / 1e6:8.3f} M machine cycles/s"
                  f"  ({ips_cpu / 1e6:.3f} M instructions per CPU second){extra}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

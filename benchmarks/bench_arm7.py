"""Benchmark: the ARM7TDMI-S core's speed, alone and as the navigation board in a run.

Run: ``python benchmarks/bench_arm7.py [--duration S] [--scenario NAME]``. Prints

* the core alone on a loop of mixed ARM instructions (data processing, a multiply, a
  conditional, a load and a store per iteration), from flash with the MAM's wait states:
  instructions and cycles per wall second: the block path with the compiled hooks and with
  the Python ones (in this run), and the per-instruction reference path;
* the navigation firmware (firmware/images/nav.elf) on the core in ``--scenario``
  (stadium_paper) for ``--duration`` simulated seconds, and the same scenario with the
  Python model, measured in the same process: each real-time factor and their ratio,
  the core's instructions, cycles and blocks per wall second.

Wall-clock figures depend on the machine and its load; the cycle counts do not.
"""

from __future__ import annotations

import argparse
import struct
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from emulator.bench import Bench  # noqa: E402
from emulator.hw.arm7.core import Arm7Core, compiled_hooks_available  # noqa: E402
from emulator.config.scenario import load_scenario  # noqa: E402

# a hand-encoded loop (ARM): r0 counts down from r1; each iteration adds, multiplies,
# compares, conditionally adds, loads and stores
LOOP = [
    0xE3A01A01,  # mov   r1, #0x1000          iterations
    0xE3A02101,  # mov   r2, #0x40000000      SRAM
    0xE59F3020,  # ldr   r3, [pc, #32]        a multiplier with m = 3
    0xE0844001,  # 1: add r4, r4, r1
    0xE0050394,  # mul   r5, r4, r3
    0xE3540C01,  # cmp   r4, #0x100
    0xC2844001,  # addgt r4, r4, #1
    0xE5826000,  # str   r6, [r2]
    0xE5926000,  # ldr   r6, [r2]
    0xE2511001,  # subs  r1, r1, #1
    0x1AFFFFF7,  # bne   1b
    0xEAFFFFFE,  # b     .
    0x00012345,  # the multiplier
]


def core_speed(reference: bool, repeats: int, compiled: bool | None = None) -> tuple[float, float]:
    """(instructions, cycles) per wall second on LOOP."""
    total_i = total_c = 0
    wall = 0.0
    for _ in range(repeats):
        core = Arm7Core(reference=reference, compiled=compiled)
        core.map_flash(0, 0x80000, b"".join(struct.pack("<I", w) for w in LOOP))
        core.map_ram(0x40000000, 0x8000)
        core.set_flash_wait(0, 2)  # MAMCR 2, MAMTIM 3
        core.reset()
        t0 = time.perf_counter()
        while core.pc != 0x2C:  # until the final "b ."
            core.run(core.cycles + 100_000)
        wall += time.perf_counter() - t0
        total_i += core.instructions
        total_c += core.cycles
    return total_i / wall, total_c / wall


def scenario_run(name: str, firmware: str, duration: float) -> tuple[float, Bench]:
    s = load_scenario(name, [f"run.duration_s={duration}", f"nav.firmware={firmware}"])
    b = Bench(s)
    b.start()
    t0 = time.perf_counter()
    b.run()
    return time.perf_counter() - t0, b


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--scenario", default="stadium_paper")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    modes = [(False, True), (False, False)] if compiled_hooks_available() else [(False, False)]
    for ref, compiled in [*modes, (True, False)]:
        ips, cps = core_speed(ref, args.repeat, compiled)
        label = ("reference (per instruction)" if ref else
                 "blocks, compiled hooks" if compiled else "blocks, Python hooks")
        print(f"core alone, {label:28s}: {ips / 1e6:7.3f} M instructions/s  {cps / 1e6:7.3f} M cycles/s")
    wall_m, _ = scenario_run(args.scenario, "model", args.duration)
    wall_b, bench = scenario_run(args.scenario, "bundled", args.duration)
    rtf_m = args.duration / wall_m
    rtf_b = args.duration / wall_b
    st = bench.nav_core.soc.stats()
    core = bench.nav_core.soc.core
    print(f"{args.scenario} {args.duration:g} s, nav = model  : {wall_m:7.2f} s wall, {rtf_m:8.1f}x real time")
    print(f"{args.scenario} {args.duration:g} s, nav = bundled: {wall_b:7.2f} s wall, {rtf_b:8.1f}x real time "
          f"(model / bundled wall = {wall_b / wall_m:.1f})")
    print(f"  the core: {st['instructions']} instructions, {st['cycles']} cycles ({st['idle_fraction']:.1%} idle), "
          f"{st['instructions'] / wall_b / 1e6:.3f} M instructions/s, {len(core._blocks)} distinct blocks, "
          f"{len(core._hooked)} correction hooks")
    for kind, v in st["markers"].items():
        print(f"  EKF {kind}: {v['count']} steps, {v['mean']:.0f} cycles mean, {v['max']} max")
    print(f"  interrupt latency (cycles): {st['irq_latency_cycles']}; stack {st['stack_max_bytes']} bytes")


if __name__ == "__main__":
    main()

"""insfil benchmarks: ratios, never asserted in tests.

    python benchmarks/run.py            # every figure
    python benchmarks/run.py kernel uart

Figures: kernel events/s (a bare schedule/run loop), UART bytes/s through
transmitter -> wire -> sampling receiver on the fast path, and (once the boards exist)
the full-run real-time factors of the performance issue.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def bench_kernel(n: int = 1_000_000) -> dict[str, float]:
    from emulator.sim.kernel import Kernel

    k = Kernel()
    counter = [0]

    def tick() -> None:
        counter[0] += 1
        if counter[0] < n:
            k.schedule(k.now + 1000, tick)

    # a heap of realistic depth: 64 independent chains
    for i in range(64):
        k.schedule(i, tick)
    t0 = time.perf_counter()
    k.run()
    wall = time.perf_counter() - t0
    return {"kernel_events": k.events_processed, "kernel_events_per_s": k.events_processed / wall}


def bench_uart(n: int = 200_000, batch: bool = False) -> dict[str, float]:
    import numpy as np

    from emulator.hw.uart import FrameFormat, UartReceiver, UartTransmitter, Wire, i8051_mode1_baud, lpc_baud
    from emulator.sim.clock import QuartzClock
    from emulator.sim.kernel import Kernel

    k = Kernel()
    tx_clk = QuartzClock("inertial", 11_059_200, offset_ppm=50)
    rx_clk = QuartzClock("nav", 12_000_000, offset_ppm=-50).derive("pclk", mul=5)
    wire = Wire("link", np.random.default_rng(1))
    tx = UartTransmitter(k, i8051_mode1_baud(tx_clk, 0xFF, 1), FrameFormat(), wire)
    got = [0]

    def sink(t: int, b: int, f: int) -> None:
        got[0] += 1

    rx = UartReceiver(k, lpc_baud(rx_clk, 47, 5, 13), FrameFormat(), wire, sink)
    if batch:
        def batch_sink(items: list) -> None:
            got[0] += len(items)

        rx.batch_sink = batch_sink
    frame = bytes(range(24))
    period = 100_000_000_000 // 10  # 24-byte frames 100 times a second

    def send() -> None:
        tx.write_bytes(frame)
        if tx.bytes_sent < n:
            k.schedule(k.now + period, send)

    k.schedule(0, send)
    t0 = time.perf_counter()
    k.run()
    wall = time.perf_counter() - t0
    tag = "uart_batched" if batch else "uart"
    return {f"{tag}_bytes": got[0], f"{tag}_bytes_per_s": got[0] / wall, f"{tag}_fast_path_fraction": rx.fast_path / max(1, got[0])}


def bench_uart_batched() -> dict[str, float]:
    """The same traffic with a sink that takes a message's bytes at once (the nav UARTs)."""
    return bench_uart(batch=True)


def _full_run(overrides: list[str]) -> tuple[float, float]:
    """(realtime factor, wall s) of a whole-process `insfil run` of stadium_paper, 600 s."""
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "emulator.cli", "run", "stadium_paper", "--quiet", "--no-plots",
             "--out", d, *sum((["--set", o] for o in overrides), [])],
            check=True, cwd=ROOT,
        )
        wall = time.perf_counter() - t0
    return 600.0 / wall, wall


def bench_full() -> dict[str, float]:
    """The performance issue's targets: whole-process real-time factors of the 600 s run."""
    rtf_exp, wall_exp = _full_run(["ekf.model=exponential"])
    rtf_off, wall_off = _full_run(["ekf.enabled=false"])
    return {
        "realtime_factor_ekf_exponential": rtf_exp, "wall_s_ekf_exponential": wall_exp,
        "realtime_factor_ekf_off": rtf_off, "wall_s_ekf_off": wall_off,
    }


def bench_ekf(steps: int = 2000) -> dict[str, float]:
    """EKF steps/s, fixed point and float64, both models (time updates only)."""
    from firmware_model.ekf import NavigationEkf
    from firmware_model.ekf_model import EkfConfig

    out: dict[str, float] = {}
    for model in ("bias-scale", "exponential"):
        for kind in ("fixed", "float"):
            cfg = EkfConfig(model=model)
            f = NavigationEkf.fixed_point(cfg) if kind == "fixed" else NavigationEkf.float64(cfg)
            from firmware_model.ekf import GpsFix

            f.time_update(0.0, 0.0, 0.0, 0.1)
            f.measurement_update(GpsFix(0.0, 0.0, 0.0, 5.0, 0.0))
            t0 = time.perf_counter()
            for i in range(1, steps + 1):
                f.time_update(i * 0.1, 0.01, 0.001, 0.1)
            out[f"ekf_{model}_{kind}_steps_per_s"] = steps / (time.perf_counter() - t0)
    return out


BENCHES = {"kernel": bench_kernel, "uart": bench_uart, "uart_batched": bench_uart_batched, "ekf": bench_ekf, "full": bench_full}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("which", nargs="*", help=f"benchmarks to run, of {sorted(BENCHES)} (default: all)")
    args = ap.parse_args()
    which = args.which or list(BENCHES)
    print(f"# {time.strftime('%Y-%m-%d')} {platform.processor() or platform.machine()} python {platform.python_version()} cpus {os.cpu_count()}")
    for name in which:
        for key, value in BENCHES[name]().items():
            print(f"{key:32s} {value:14,.1f}" if isinstance(value, float) else f"{key:32s} {value:14,}")
    print(f"{'peak_rss_mb':32s} {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:14,.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

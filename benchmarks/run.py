"""insfil benchmarks: ratios, never asserted in tests.

    python benchmarks/run.py            # every figure
    python benchmarks/run.py kernel uart
    python benchmarks/run.py uart_batched --repeat 9
    python benchmarks/run.py full sweep --repeat 3   # medians of whole runs, of J=2/J=1 pairs
    python benchmarks/run.py floor --repeat 3        # a run's fixed cost, and the ceiling it sets
    python benchmarks/run.py replay --repeat 3       # replay of a 600 s recording against insfil run
    python benchmarks/run.py firmware                # stadium_paper 600 s: inertial model vs bundled C on the core

Figures: kernel events/s (a bare schedule/run loop), UART bytes/s through
transmitter -> wire -> sampling receiver on the fast path, and (once the boards exist)
the full-run real-time factors of the performance issue.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import statistics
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


_WARM: list[bool] = []


def _child_env() -> dict[str, str]:
    """The environment of the timed processes: with a bytecode cache, as an installed
    package has one (a cache of its own under the temp directory, filled by a warm-up run)."""
    import tempfile

    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPYCACHEPREFIX"] = os.path.join(tempfile.gettempdir(), "insfil-bench-pycache")
    return env


def _warm_up(env: dict[str, str]) -> None:
    """One short run, untimed, that fills the bytecode cache (once per benchmark process)."""
    import subprocess
    import tempfile

    if not _WARM:
        with tempfile.TemporaryDirectory() as d:
            subprocess.run([sys.executable, "-m", "emulator.cli", "run", "stadium_paper", "--quiet", "--no-plots",
                            "--set", "run.duration_s=0.1", "--out", d], check=True, cwd=ROOT, env=env)
        _WARM.append(True)


def _insfil_run(scenario: str, overrides: list[str], *, pure: bool = False) -> tuple[float, float]:
    """(wall s, peak RSS MB) of a whole-process ``insfil run SCENARIO --quiet --no-plots``
    (``pure``: with INSFIL_PURE=1, the pure-Python MCS-51 loop)."""
    import subprocess
    import tempfile

    env = _child_env()
    env.pop("INSFIL_PURE", None)
    if pure:
        env["INSFIL_PURE"] = "1"
    _warm_up(env)
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        proc = subprocess.Popen(
            [sys.executable, "-m", "emulator.cli", "run", scenario, "--quiet", "--no-plots",
             "--out", d, *sum((["--set", o] for o in overrides), [])],
            cwd=ROOT, env=env,
        )
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
    if status != 0:
        raise SystemExit(f"insfil run {scenario} {' '.join(overrides)} failed (wait status {status})")
    return wall, usage.ru_maxrss / 1024


def _full_run(overrides: list[str]) -> tuple[float, float, float]:
    """(realtime factor, wall s, peak RSS MB) of stadium_paper, 600 s."""
    wall, rss = _insfil_run("stadium_paper", overrides)
    return 600.0 / wall, wall, rss


def bench_full() -> dict[str, float]:
    """The performance issue's targets: whole-process real-time factors of the 600 s run."""
    rtf_exp, wall_exp, rss_exp = _full_run(["ekf.model=exponential"])
    rtf_off, wall_off, rss_off = _full_run(["ekf.enabled=false"])
    return {
        "realtime_factor_ekf_exponential": rtf_exp, "wall_s_ekf_exponential": wall_exp,
        "peak_rss_mb_ekf_exponential": rss_exp,
        "realtime_factor_ekf_off": rtf_off, "wall_s_ekf_off": wall_off, "peak_rss_mb_ekf_off": rss_off,
    }


def bench_firmware() -> dict[str, float]:
    """stadium_paper (600 s, or INSFIL_BENCH_FIRMWARE_S), EKF on: the inertial firmware as the
    Python model and as the bundled C image on the MCS-51 core, whole processes, one after
    the other in this run; their real-time factors and the ratio. The bundled image runs
    twice: on the compiled MCS-51 loop (the default where it is built) and on the
    pure-Python one (INSFIL_PURE=1), so the compiled loop's gain is measured in the same run."""
    from emulator.hw.mcs51.core import compiled_loop_available

    duration = float(os.environ.get("INSFIL_BENCH_FIRMWARE_S", "600"))
    common = [f"run.duration_s={duration:g}"]
    bundled = [*common, "inertial_board.firmware=bundled"]
    wall_model, _ = _insfil_run("stadium_paper", common)
    wall_core, rss_core = _insfil_run("stadium_paper", bundled)
    wall_pure, _ = _insfil_run("stadium_paper", bundled, pure=True)
    return {
        "firmware_duration_s": duration,
        "mcs51_loop_compiled": float(compiled_loop_available()),
        "realtime_factor_inertial_model": duration / wall_model,
        "realtime_factor_inertial_bundled": duration / wall_core,
        "realtime_factor_inertial_bundled_pure": duration / wall_pure,
        "wall_s_inertial_model": wall_model, "wall_s_inertial_bundled": wall_core,
        "wall_s_inertial_bundled_pure": wall_pure,
        "slowdown_bundled_over_model": wall_core / wall_model,
        "speedup_compiled_over_pure": wall_pure / wall_core,
        "peak_rss_mb_inertial_bundled": rss_core,
    }


def bench_serve_cores() -> dict[str, float]:
    """``insfil serve stadium_paper`` at 1x with both boards on their cores (issue 20: keeps
    pace with its worst output lateness under 20 ms), INSFIL_BENCH_SERVE_S simulated
    seconds (default 60), a host pty nobody reads; the pacing facts of its run_info.json.
    Wall-clock facts of this machine at this moment: a benchmark figure, never a test."""
    import json
    import subprocess
    import tempfile

    duration = float(os.environ.get("INSFIL_BENCH_SERVE_S", "60"))
    env = _child_env()
    _warm_up(env)
    with tempfile.TemporaryDirectory() as d:
        subprocess.run(
            [sys.executable, "-m", "emulator.cli", "serve", "stadium_paper", "--quiet", "--no-plots",
             "--firmware", "inertial=bundled", "--firmware", "nav=bundled", "--speed", "1",
             "--duration", f"{duration:g}", "--pty", f"host={d}/host", "--out", f"{d}/run"],
            cwd=ROOT, env=env, check=True, stdout=subprocess.DEVNULL)
        serve = json.loads(Path(d, "run", "run_info.json").read_text())["serve"]
    return {
        "serve_cores_duration_s": duration,
        "serve_cores_worst_output_lateness_ms": float(serve["worst_output_lateness_ms"]),
        "serve_cores_worst_kernel_lag_ms": float(serve["worst_kernel_lag_ms"]),
        "serve_cores_kept_up": float(bool(serve["kept_up"])),
    }


def _wall_of(argv: list[str], env: dict[str, str]) -> float:
    import subprocess

    t0 = time.perf_counter()
    subprocess.run(argv, check=True, cwd=ROOT, env=env, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def bench_floor() -> dict[str, float]:
    """Where the whole-process time of a run goes before and besides the simulation, and the
    real-time factors that follow from it: the interpreter's start, numpy's import, a run
    of 0.1 s (imports, scenario, bench, outputs: the fixed cost of every run) and the 600 s
    runs less that fixed cost. ``realtime_factor_ceiling_*`` is 600 s / the fixed cost: what
    no speed-up of the simulation can pass without a faster start."""
    env = _child_env()
    _warm_up(env)
    out: dict[str, float] = {
        "interpreter_start_wall_s": _wall_of([sys.executable, "-c", "pass"], env),
        "numpy_import_wall_s": _wall_of([sys.executable, "-c", "import numpy"], env),
    }
    for label, override in (("ekf_exponential", "ekf.model=exponential"), ("ekf_off", "ekf.enabled=false")):
        fixed, _ = _insfil_run("stadium_paper", ["run.duration_s=0.1", override])
        whole, _ = _insfil_run("stadium_paper", [override])
        out[f"fixed_cost_wall_s_{label}"] = fixed
        out[f"simulation_wall_s_{label}"] = whole - fixed
        out[f"realtime_factor_of_simulation_alone_{label}"] = 600.0 / (whole - fixed)
        out[f"realtime_factor_ceiling_{label}"] = 600.0 / fixed
    return out


def bench_memory() -> dict[str, float]:
    """Peak RSS of urban_tunnel stretched to 1 h and 4 h (INSFIL_BENCH_HOURS="1,4,24" to choose)."""
    hours = [float(h) for h in os.environ.get("INSFIL_BENCH_HOURS", "1,4").split(",")]
    out: dict[str, float] = {}
    for h in hours:
        wall, rss = _insfil_run("urban_tunnel", [f"run.duration_s={h * 3600:g}"])
        out[f"peak_rss_mb_{h:g}h"] = rss
        out[f"realtime_factor_{h:g}h"] = h * 3600 / wall
    out["peak_rss_ratio_last_to_first"] = out[f"peak_rss_mb_{hours[-1]:g}h"] / out[f"peak_rss_mb_{hours[0]:g}h"]
    return out


def bench_sweep(points: int = 8, duration_s: float | None = None) -> dict[str, float]:
    """Sweep throughput, J = 2 against J = 1: points of stadium_paper per wall second.

    Points of 120 s by default; INSFIL_BENCH_SWEEP_S sets another length (600: whole runs,
    as a Monte Carlo sweep has them; shorter points weigh the pool's start more). Read it
    against machine_two_process_scaling, the ceiling this machine gives at the time."""
    if duration_s is None:
        duration_s = float(os.environ.get("INSFIL_BENCH_SWEEP_S", "120"))
    import subprocess
    import tempfile

    out: dict[str, float] = {}
    _warm_up(_child_env())
    for jobs in (1, 2):
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            subprocess.run(
                [sys.executable, "-m", "emulator.cli", "sweep", "stadium_paper", "--quiet",
                 "--vary", f"run.seed=1:{points}:{points}", "--set", f"run.duration_s={duration_s:g}",
                 "--jobs", str(jobs), "--out", d],
                check=True, cwd=ROOT, stdout=subprocess.DEVNULL, env=_child_env(),
            )
            wall = time.perf_counter() - t0
        out[f"sweep_points_per_s_jobs{jobs}"] = points / wall
    out["sweep_speedup_jobs2_over_jobs1"] = out["sweep_points_per_s_jobs2"] / out["sweep_points_per_s_jobs1"]
    out["machine_two_process_scaling"] = _two_process_scaling()
    return out


def _two_process_scaling() -> float:
    """What this machine gives two CPU-bound processes at once: 2 x (time of one alone) /
    (time of two side by side), for a plain Python loop. The ceiling of any J = 2 speed-up;
    on a shared VM it moves with the neighbours (1.6 - 2.0 seen here)."""
    import subprocess

    loop = "import time\nt = time.perf_counter()\nx = 0\nfor i in range(15_000_000): x += i\nprint(time.perf_counter() - t)"

    def spin(n: int) -> float:
        procs = [subprocess.Popen([sys.executable, "-c", loop], stdout=subprocess.PIPE, text=True) for _ in range(n)]
        return max(float(p.communicate()[0]) for p in procs)

    return 2 * spin(1) / spin(2)


def bench_ekf(steps: int = 2000) -> dict[str, float]:
    """EKF steps/s, fixed point and float64, both models (time updates only)."""
    from firmware_model.ekf.filter import NavigationEkf
    from firmware_model.ekf.model import EkfConfig

    out: dict[str, float] = {}
    for model in ("bias-scale", "exponential"):
        for kind in ("fixed", "float"):
            cfg = EkfConfig(model=model)
            f = NavigationEkf.fixed_point(cfg) if kind == "fixed" else NavigationEkf.float64(cfg)
            from firmware_model.ekf.filter import GpsFix

            f.time_update(0.0, 0.0, 0.0, 0.1)
            f.measurement_update(GpsFix(0.0, 0.0, 0.0, 5.0, 0.0))
            t0 = time.perf_counter()
            for i in range(1, steps + 1):
                f.time_update(i * 0.1, 0.01, 0.001, 0.1)
            out[f"ekf_{model}_{kind}_steps_per_s"] = steps / (time.perf_counter() - t0)
    return out


def bench_instructions(seconds: float = 60.0) -> dict[str, float]:
    """Instructions (valgrind's callgrind) the interpreter executes per simulated second of
    stadium_paper with the EKF off: a 1 s run subtracted from a (1 + seconds) s run, so the
    start is not in it. A count, not a time: the same on a busy and a quiet machine, the
    figure to compare a speed change by on a VM whose neighbours move timings by +-25 %.
    About 40 s; needs valgrind (skipped, with a note, where it is missing)."""
    import re
    import shutil
    import subprocess
    import tempfile

    if shutil.which("valgrind") is None:
        print("# instructions: valgrind is not installed (apt-get install valgrind); skipped")
        return {}
    env = _child_env()
    _warm_up(env)

    def count(duration: float) -> int:
        with tempfile.TemporaryDirectory() as d:
            proc = subprocess.run(
                ["valgrind", "--tool=callgrind", f"--callgrind-out-file={d}/cg.out", sys.executable, "-m",
                 "emulator.cli", "run", "stadium_paper", "--quiet", "--no-plots", "--out", f"{d}/run",
                 "--set", f"run.duration_s={duration:g}", "--set", "ekf.enabled=false"],
                cwd=ROOT, env=env, capture_output=True, text=True,
            )
        found = re.search(r"Collected : (\d+)", proc.stderr)
        if proc.returncode != 0 or found is None:
            raise SystemExit(f"callgrind run failed:\n{proc.stderr[-2000:]}")
        return int(found.group(1))

    start = count(1.0)
    total = count(1.0 + seconds)
    return {"instructions_start": start, "instructions_per_sim_s_ekf_off": (total - start) / seconds}


_RECORDING: Path | None = None


def _recording() -> Path:
    """A 600 s stadium_paper recording made by insfil (``run.captures``), once per benchmark
    process, untimed; removed when the process exits."""
    global _RECORDING
    if _RECORDING is None:
        import atexit
        import shutil
        import subprocess
        import tempfile

        d = Path(tempfile.mkdtemp(prefix="insfil-bench-recording-"))
        atexit.register(shutil.rmtree, d, True)
        subprocess.run([sys.executable, "-m", "emulator.cli", "run", "stadium_paper", "--quiet", "--no-plots",
                        "--force", "--set", "run.captures=true", "--out", str(d)], cwd=ROOT, env=_child_env(), check=True)
        _RECORDING = d
    return _RECORDING


def _insfil_replay(recording: Path) -> tuple[float, float, float]:
    """(wall s, peak RSS MB, CPU s) of a whole-process ``insfil replay RECORDING --quiet --no-plots``."""
    import subprocess
    import tempfile

    env = _child_env()
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        proc = subprocess.Popen([sys.executable, "-m", "emulator.cli", "replay", str(recording), "--quiet",
                                 "--no-plots", "--out", d], cwd=ROOT, env=env)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
    if status != 0:
        raise SystemExit(f"insfil replay {recording} failed (wait status {status})")
    return wall, usage.ru_maxrss / 1024, usage.ru_utime + usage.ru_stime


def _insfil_run_cpu(scenario: str) -> tuple[float, float, float]:
    """(wall s, peak RSS MB, CPU s) of a whole-process ``insfil run SCENARIO --quiet --no-plots``
    (as :func:`_insfil_run`, with the child's CPU time: less moved by busy neighbours)."""
    import subprocess
    import tempfile

    env = _child_env()
    _warm_up(env)
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        proc = subprocess.Popen([sys.executable, "-m", "emulator.cli", "run", scenario, "--quiet", "--no-plots",
                                 "--out", d], cwd=ROOT, env=env)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
    if status != 0:
        raise SystemExit(f"insfil run {scenario} failed (wait status {status})")
    return wall, usage.ru_maxrss / 1024, usage.ru_utime + usage.ru_stime


def bench_replay() -> dict[str, float]:
    """Replay of a 600 s stadium_paper recording through the navigation firmware model and
    its EKF against ``insfil run stadium_paper`` (600 s), both whole processes, back to
    back in this benchmark run (target: replay at least 2x as fast)."""
    rec = _recording()
    run_wall, run_rss, run_cpu = _insfil_run_cpu("stadium_paper")
    rep_wall, rep_rss, rep_cpu = _insfil_replay(rec)
    return {
        "run_wall_s": run_wall, "replay_wall_s": rep_wall, "replay_speedup": run_wall / rep_wall,
        "run_cpu_s": run_cpu, "replay_cpu_s": rep_cpu, "replay_cpu_speedup": run_cpu / rep_cpu,
        "replay_realtime_factor": 600.0 / rep_wall, "run_peak_rss_mb": run_rss, "replay_peak_rss_mb": rep_rss,
    }


BENCHES = {
    "kernel": bench_kernel, "uart": bench_uart, "uart_batched": bench_uart_batched, "ekf": bench_ekf,
    "full": bench_full, "floor": bench_floor, "sweep": bench_sweep, "memory": bench_memory, "instructions": bench_instructions,
    "replay": bench_replay,
    "firmware": bench_firmware, "serve_cores": bench_serve_cores,
}


#: benchmarks quick enough to repeat by default; a figure is the median of the repeats
#: (this machine is a VM whose neighbours make single runs vary by +-25 %). The others
#: (full, floor, sweep, memory) run once unless --repeat is given.
REPEATED = {"kernel", "uart", "uart_batched", "ekf"}
#: figures that get a median, min and max over repeats
_RATE_MARKS = ("_per_s", "realtime_factor", "wall_s", "speedup", "scaling", "cpu_s")


def run_repeated(fn, repeat: int) -> dict[str, float]:
    """Median of ``repeat`` runs for every rate, real-time factor, wall time and ratio, with
    its min and max. A sweep's J = 2 / J = 1 ratio is taken within each run (its two
    sweeps back to back), so the median is of ratios of neighbouring measurements."""
    runs = [fn() for _ in range(repeat)]
    out: dict[str, float] = {}
    for key, value in runs[0].items():
        if repeat > 1 and isinstance(value, float) and any(m in key for m in _RATE_MARKS):
            values = sorted(r[key] for r in runs)
            out[key] = float(statistics.median(values))
            out[key + "_min"] = float(values[0])
            out[key + "_max"] = float(values[-1])
        else:
            out[key] = value
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("which", nargs="*", help=f"benchmarks to run, of {sorted(BENCHES)} (default: all)")
    ap.add_argument("--repeat", type=int, default=None, metavar="N",
                    help="runs of each benchmark; figures are their median, with min and max "
                         "(default: 5 for kernel, uart, uart_batched and ekf; 1 for full, floor, sweep and memory)")
    args = ap.parse_args()
    which = args.which or list(BENCHES)
    unknown = [w for w in which if w not in BENCHES]
    if unknown:
        ap.error(f"unknown benchmark {unknown[0]!r}; choose from {', '.join(sorted(BENCHES))}")
    print(f"# {time.strftime('%Y-%m-%d')} {platform.processor() or platform.machine()} python {platform.python_version()} cpus {os.cpu_count()}")
    for name in which:
        repeat = max(1, args.repeat) if args.repeat is not None else (5 if name in REPEATED else 1)
        for key, value in run_repeated(BENCHES[name], repeat).items():
            if isinstance(value, float):
                print(f"{key:32s} {value:14,.3f}" if abs(value) < 10 else f"{key:32s} {value:14,.1f}")
            else:
                print(f"{key:32s} {value:14,}")
    print(f"{'peak_rss_mb':32s} {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:14,.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

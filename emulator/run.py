"""One run of a scenario: the bench, its outputs, the summary (the Python API lives here too).

``execute(scenario, out_dir)`` is what ``insfil run`` does; :func:`run_scenario` is the
same for users' scripts and notebooks::

    from emulator.run import run_scenario
    result = run_scenario("stadium_paper", overrides=["run.duration_s=20"], out_dir="out")
    result.summary["sync"]["error_us"]["max_abs"]
    result.timeseries("sync")["error_us_ch0"]        # numpy array

Determinism: summary.json and the time series depend only on the scenario and its seed;
wall-clock facts go to run_info.json alone.
"""

from __future__ import annotations

import json
import math
import platform
import signal
import sys
import time
from collections.abc import Mapping, Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from emulator import __version__
from emulator.bench import Bench
from emulator.debugging import DebugSession
from emulator.errors import EmulatorError, InertialFirmwareFault, NoOutputError, RunFailed
from emulator.faults import apply_faults, fault_entries
from emulator.firmware import firmware_symbols as symbols_of
from emulator.hw.arm7.errors import Arm7Fault
from emulator.outputs import plots as plot_mod
from emulator.outputs.captures import captures_for_run
from emulator.outputs.outdir import MARKER, OutputDir, write_output_bytes
from emulator.outputs.series import attach_timeseries
from emulator.outputs.timeseries import TimeSeries
from emulator.outputs.vcd import trace_for_run
from emulator.config.scenario import load_scenario, write_resolved
from emulator.config.schema import Scenario
from emulator.sim.time import PS_PER_S, PS_PER_US
from firmware_model.nav.host import TX_RING_BYTES

OUTPUT_MARKER = MARKER


class Interrupted(EmulatorError):
    """SIGINT or SIGTERM arrived during a run; ``signum`` says which. ``at_s`` (simulated
    time reached), ``out_dir`` and ``while_plotting`` say where it stopped, when known."""

    def __init__(self, signum: int, *, at_s: float | None = None, out_dir: Path | None = None,
                 while_plotting: bool = False) -> None:
        super().__init__(f"interrupted by signal {signum}")
        self.signum = signum
        self.at_s = at_s
        self.out_dir = out_dir
        self.while_plotting = while_plotting

    def describe(self) -> str:
        """The CLI's one line: ``interrupted at 145.4 s simulated; outputs in runs/...``."""
        text = "interrupted"
        if self.at_s is not None:
            text += f" at {self.at_s:.1f} s simulated"
        if self.while_plotting:
            text += ", while drawing the plots (not all were drawn)"
        if self.out_dir is not None:
            text += f"; outputs in {self.out_dir}"
        return text


class _PlotsInterrupted(BaseException):
    """Raised by the signal handler to stop drawing plots (a BaseException, so no plotting
    code's ``except Exception`` can swallow it)."""


def plots_available() -> bool:
    """Whether plots can be drawn (matplotlib, the ``plot`` extra, is importable)."""
    return plot_mod.matplotlib_available()


PLOTS_SKIPPED = "plots skipped: matplotlib is not installed; pip install 'insfil[plot]'"


def _r(x: float, nd: int = 6) -> float:
    """Round for the summary (stable text across platforms)."""
    if x is None or not math.isfinite(x):
        return 0.0
    return round(float(x), nd)


def build_summary(bench: Bench, status: str, elapsed_ps: int) -> dict[str, Any]:
    s = bench.scenario
    nav = bench.nav
    c = nav.counters
    inertial = bench.inertial
    link_baud_nav = float(bench.nav_link_tx.baud.nominal_baud)
    link_baud_inertial = float(bench.inertial_tx.baud.nominal_baud)
    bits = bench.nav_link_tx.fmt.bits_per_frame
    frames_sent = bench.frames_completed
    frames_received: int | None = c.sets_received
    crc_failed: int | None = c.frames_crc_failed
    fixes = c.fixes
    nmea_accepted: int | None = c.nmea_accepted
    nmea_rejected: int | None = c.nmea_rejected
    sets_duplicated: int = c.sets_duplicated
    nav_fe, nav_overruns = bench.nav_link_uart.framing_errors, bench.nav_link_uart.overruns
    core = getattr(bench, "nav_core", None)
    if core is not None:
        nav_fe, nav_overruns = core.link_receiver_errors()  # the LPC2368's UART1, not the model's
        # measured from the navigation core: its GpsFix messages; its own counters, read from
        # its RAM (by the image's DWARF), else from its last Status message, else unknown
        fixes = core.fixes
        fw = core.firmware_counters()
        st = core.last_status
        if fw is not None:
            frames_received, crc_failed = fw["sets_received"], fw["frames_crc_failed"]
            nmea_accepted, nmea_rejected = fw["nmea_accepted"], fw["nmea_rejected"]
            sets_duplicated = fw["sets_duplicated"]
        else:
            frames_received = None if st is None else st.sets_received
            crc_failed = None if st is None else st.frames_crc_failed
            nmea_accepted = None if st is None else st.nmea_accepted
            nmea_rejected = None if st is None else st.nmea_rejected
            # not in the Status message: the model's books (zero), as the contract's integer
    frames_lost = None if frames_received is None else max(0, frames_sent - frames_received)
    adc_times = []
    for ch in bench.inertial_cfg.channels:
        mean = bench.adc.conversion_stats[ch].mean_ps
        adc_times.append(_r(mean / PS_PER_US, 4) if mean else 0.0)
    lat = bench.latency_us
    err = bench.sync.error_us
    summary: dict[str, Any] = {
        "status": status,
        "scenario": s.name,
        "seed": s.run.seed,
        "duration_s": _r(elapsed_ps / PS_PER_S, 9),
        "events": bench.kernel.events_processed,
        "notes": list(s.notes) + bench.notes + _host_notes(bench),
        "link": {
            "baud_nav": _r(link_baud_nav, 3),
            "baud_inertial": _r(link_baud_inertial, 3),
            "char_time_us": _r(bits / link_baud_inertial * 1e6, 4),
            "frames_sent": frames_sent,
            "frames_received": frames_received,
            "frames_lost": frames_lost,
            "frames_crc_failed": crc_failed,
            "framing_errors": nav_fe + bench.inertial_serial.framing_errors,
            "bytes_dropped": bench.up_wire.frames_dropped + bench.down_wire.frames_dropped + nav_overruns,
        },
        "adc": {
            "conversion_time_us": adc_times,
            "set_conversion_time_us": _r(sum(adc_times), 4),
        },
        "sync": {
            "mode": s.sync.mode,
            # no start measured, no set joined: null, not a 0 that reads as perfect sync
            "start_latency_us": ({"min": _r(lat.lo, 4), "mean": _r(lat.mean, 4), "max": _r(lat.hi, 4)} if lat.n
                                 else {"min": None, "mean": None, "max": None}),
            "error_us": ({"max_abs": _r(err.max_abs, 4), "rms": _r(err.rms, 4), "final": _r(err.last, 4)}
                         if bench.sync.sets_total else {"max_abs": None, "rms": None, "final": None}),
            "sets_total": bench.sync.sets_total,
            "sets_lost": frames_lost,
            "sets_duplicated": sets_duplicated,
            "mid_cycle_starts": inertial.mid_cycle_starts,
        },
        "gps": {
            "fixes": fixes,
            "nmea_sentences": nmea_accepted,
            "nmea_rejected": nmea_rejected,
            "outages": [[_r(a, 6), _r(b, 6)] for a, b in s.gps.outages],
        },
        "inertial_cpu": bench.inertial_cpu_summary(elapsed_ps),
        "nav_cpu": _nav_cpu_summary(bench, elapsed_ps),
        "ekf": bench.ekf_summary(elapsed_ps),
        "faults": fault_entries(bench),
    }
    return summary


def _nav_cpu_summary(bench: Bench, elapsed_ps: int) -> dict[str, Any]:
    """summary ``nav_cpu``: the model's load and latency figures; the executed ones from the
    ARM7 core when nav.firmware is not 'model' (null for the model, which runs no instructions)."""
    core = getattr(bench, "nav_core", None)
    if core is not None:
        executed = core.nav_cpu_summary()
        lat = executed["irq_latency_cycles"]
        cclk = core.soc.cclk_hz()
        worst = max((v["max"] for v in lat.values()), default=0)
        return {
            "load_percent": _r(100.0 * (1.0 - executed["idle_fraction"]), 4),
            "max_irq_latency_us": _r(float(worst * 10**6 / cclk), 4),
            **executed,
        }
    return {
        "load_percent": _r(bench.nav_cpu.load_percent(elapsed_ps), 4),
        "max_irq_latency_us": _r(bench.nav_cpu.max_latency_ps / PS_PER_US, 4),
        # the navigation MCU as executed: the model runs no instructions
        "executed": "model",
        "instructions": None,
        "cycles": None,
        "idle_fraction": None,
        "irq_latency_cycles": None,
        "stack_max_bytes": None,
        "ekf_cycles_per_step": {"mean": None, "max": None},
    }


def firmware_symbols(scenario: Scenario, board: str):  # noqa: ANN201 - emulator.symbols.Symbols
    """The symbols of the firmware ``board`` runs ("inertial" or "nav"); empty without them."""
    return symbols_of(board, scenario.inertial_board.firmware if board == "inertial" else scenario.nav.firmware)


def fault_location(scenario: Scenario, board: str, pc: int) -> dict[str, str]:
    """``{"function": name, "source_line": "name (file.c:LINE)"}`` for a fault at ``pc`` of
    ``board``'s firmware, as far as its symbols say; {} without symbols."""
    try:
        syms = firmware_symbols(scenario, board)
    except Exception:  # noqa: BLE001 - a report must not fail on a symbol file it cannot read
        return {}
    fn = syms.function_at(pc)
    if fn is None:
        return {}
    out = {"function": fn}
    line = syms.line_at(pc)
    if line is not None:
        out["source_line"] = f"{fn} ({line[0]}:{line[1]})"
    return out


def error_summary(bench: Bench, elapsed_ps: int, failure: BaseException) -> dict[str, Any]:
    """The summary of a run that a bug in a model stopped at ``elapsed_ps``: every figure up
    to there when the books can still be read, with ``status: "error"`` and an ``error``
    block saying what failed and when (simulated time)."""
    where: dict[str, Any] = {"message": f"{type(failure).__name__}: {failure}", "at_s": _r(elapsed_ps / PS_PER_S, 9)}
    if isinstance(failure, InertialFirmwareFault):
        # the firmware under test faulted on the MCS-51 core
        where.update({
            "board": failure.board, "kind": failure.kind, "pc": f"0x{failure.pc:04X}",
            "opcode": None if failure.opcode is None else f"0x{failure.opcode:02X}",
            "at_s": _r(failure.t_ps / PS_PER_S, 9),
        })
    elif isinstance(failure, Arm7Fault):
        # the navigation firmware faulted on the ARM7 core
        where.update({
            "message": _describe(failure, "nav"), "at_s": _r(failure.time_ps / PS_PER_S, 9),
            "board": "nav", "kind": failure.kind, "pc": f"0x{failure.pc:08X}",
            "mode": failure.mode, "state": failure.state, "cycle": failure.cycle,
        })
    board = firmware_board(failure)
    if board is not None:
        where.update(fault_location(bench.scenario, board, failure.pc))  # type: ignore[attr-defined]
    try:
        summary = build_summary(bench, "error", elapsed_ps)
    except Exception:  # noqa: BLE001 - the books are broken too: say what is certain
        s = bench.scenario
        summary = {"status": "error", "scenario": s.name, "seed": s.run.seed,
                   "duration_s": _r(elapsed_ps / PS_PER_S, 9), "events": bench.kernel.events_processed,
                   "notes": list(s.notes)}
    summary["error"] = where
    return summary


def firmware_board(failure: BaseException) -> str | None:
    """``"inertial"`` or ``"nav"`` when ``failure`` is a fault of that board's firmware on its
    core, None for any other exception."""
    if isinstance(failure, InertialFirmwareFault):
        return "inertial"
    if isinstance(failure, Arm7Fault):
        return "nav"
    return None


def _describe(failure: BaseException, board: str | None) -> str:
    return f"nav firmware: {failure}" if board == "nav" else str(failure)


def run_failed(bench: Bench, elapsed_ps: int, failure: BaseException, out_dir: Path | None) -> RunFailed:
    """The :class:`~emulator.errors.RunFailed` to raise from ``failure``, which stopped the
    run at ``elapsed_ps``; ``out_dir``: where summary.json (status "error") was written, or
    None. A firmware fault is located in the firmware's symbols (``where``)."""
    board = firmware_board(failure)
    where = None
    if board is not None:
        located = fault_location(bench.scenario, board, failure.pc)  # type: ignore[attr-defined]
        if located:
            where = located.get("source_line", located["function"])
    return RunFailed(failure, stopped_at_s=elapsed_ps / PS_PER_S, out_dir=out_dir, board=board, where=where,
                     description=_describe(failure, board))


def start_bench(bench: Bench) -> None:
    """``bench.start()``; a fault of the inertial firmware while it boots (before the run, no
    files written yet) is raised as :class:`~emulator.errors.RunFailed`."""
    try:
        bench.start()
    except InertialFirmwareFault as fault:
        raise RunFailed(fault, stopped_at_s=bench.kernel.now / PS_PER_S, board="inertial",
                        description=_describe(fault, "inertial")) from fault


def write_json(path: Path, data: Any) -> None:
    """Write ``path`` atomically, never through a symbolic link (:mod:`emulator.outputs.outdir`)."""
    write_output_bytes(path, (json.dumps(data, indent=2, sort_keys=False) + "\n").encode("utf-8"))


@dataclass
class RunResult:
    """What a run leaves: the summary, and where its files are."""

    summary: dict[str, Any]
    out_dir: Path | None
    wall_s: float
    plots_skipped: str | None = None  # why no plots were drawn though asked for (matplotlib missing)

    def timeseries(self, name: str) -> dict[str, np.ndarray]:
        """A time series CSV as named numpy columns (floats; empty cells are nan)."""
        if self.out_dir is None:
            raise NoOutputError("this run wrote no files (out_dir was None)")
        path = self.out_dir / "timeseries" / f"{name}.csv"
        with open(path, encoding="ascii") as fh:
            header = fh.readline().strip().split(",")
        if path.stat().st_size <= len(",".join(header)) + 1:
            return {h: np.array([]) for h in header}
        data = np.genfromtxt(path, delimiter=",", skip_header=1, dtype=float, ndmin=2)
        return {h: data[:, i] for i, h in enumerate(header)}


Progress = Callable[[float, float, float], None]  # (simulated s, duration s, wall s)


def _host_notes(bench: Any) -> list[str]:
    """A note when the host port dropped messages (its transmit ring was full)."""
    port = getattr(bench, "host_port", None)
    if port is None or not port.messages_dropped:
        return []
    return [f"host: {port.messages_dropped} messages ({port.bytes_dropped} bytes) dropped: the UART2 "
            f"transmit ring ({TX_RING_BYTES} bytes) was full"]


def prepare_output_dir(out_dir: Path, scenario: str | None = None, started_at: str | None = None) -> OutputDir:
    """Create ``out_dir`` and mark it an insfil output directory; if an earlier run wrote
    there, remove the files its manifest lists and nothing else (so no file of the earlier
    run sits beside the new summary as if it were the new run's, and no file of the
    user's is ever deleted). A symbolic link where the run writes is refused
    (:class:`~emulator.outputs.outdir.OutputPathError`); see :mod:`emulator.outputs.outdir`."""
    return OutputDir.prepare(out_dir, scenario=scenario, started_at=started_at)


def execute(
    scenario: Scenario,
    out_dir: Path | None,
    *,
    progress: Progress | None = None,
    handle_signals: bool = False,
    plots: bool = True,
    gdb: Mapping[str, tuple[str, int]] | None = None,
    gdb_wait: bool = True,
    setup: Callable[[Bench], None] | None = None,
) -> RunResult:
    """Run ``scenario``; write its files to ``out_dir`` (None: no files). Returns the result.

    ``setup(bench)``: called with the :class:`~emulator.bench.Bench` before it starts, to
    attach listeners (as ``insfil_serve``'s ``setup``); it must not change the run.

    ``gdb``: {board: (host, port)}: a GDB remote server on that board's core
    (:mod:`emulator.debugging`); with ``gdb_wait`` the core is held at reset until a client
    connects and continues it. A halt stops the whole bench; the outputs are those of the
    same run without gdb.

    With ``handle_signals``, SIGINT and SIGTERM stop the run at the next simulated
    second: files are flushed and closed, summary.json says ``"interrupted"``, and
    :class:`Interrupted` is raised afterwards so the caller can exit 130 or 143.

    An exception out of the models (a bug, or a fault of the firmware under test) is handled
    the same way: the files are closed, summary.json says ``"error"`` (with the figures so
    far and an ``error`` block naming the exception and the simulated time), and
    :class:`~emulator.errors.RunFailed` is raised from the exception, with when the run
    stopped, where its files are and, for a firmware fault, which board and where in its code.
    """
    started_at = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    t_wall0 = time.monotonic()
    series = None
    if out_dir is not None:
        prepare_output_dir(out_dir, scenario.name, started_at)
        write_resolved(scenario, out_dir / "scenario.resolved.toml")
        if scenario.run.timeseries:
            series = TimeSeries(out_dir / "timeseries", scenario.run.timeseries_decimation)
    bench = Bench(scenario)
    apply_faults(bench)  # [[faults]], on the wires, boards and receiver the bench built
    if setup is not None:
        setup(bench)
    if series is not None:
        attach_timeseries(bench, series)
    debuggers = None
    if gdb:
        debuggers = DebugSession(bench, gdb, wait=gdb_wait)
    start_bench(bench)
    trace = trace_for_run(bench, out_dir)  # None unless run.trace and an output directory
    captures = captures_for_run(bench, out_dir)  # None unless run.captures
    caught: list[int] = []
    old_handlers: dict[int, Any] = {}
    if handle_signals:
        def on_signal(signum: int, _frame: object) -> None:
            caught.append(signum)
            bench.kernel.stop()

        for sig in (signal.SIGINT, signal.SIGTERM):
            old_handlers[sig] = signal.signal(sig, on_signal)
    # the handlers stay until the end: a signal while the files are written or the plots
    # drawn is the run's too (never swallowed, never a "complete" run cut short)
    status = "complete"
    try:
        failure: Exception | None = None
        step = PS_PER_S
        t = 0
        try:
            while t < bench.duration_ps:
                t = min(t + step, bench.duration_ps)
                bench.run(t)
                bench.end_of_second(bench.kernel.now)
                if series is not None:
                    series.flush()
                if caught:
                    status = "interrupted"
                    break
                if progress is not None:
                    progress(bench.kernel.now / PS_PER_S, bench.duration_ps / PS_PER_S, time.monotonic() - t_wall0)
        except Exception as exc:  # noqa: BLE001 - a bug in a model: keep what the run has so far, then re-raise
            status = "error"
            failure = exc
        finally:
            elapsed = bench.duration_ps if status == "complete" else bench.kernel.now
            closing_failure: Exception | None = None
            for close in (lambda: bench.finish(elapsed), *(f.close for f in (series, trace, captures) if f is not None)):
                try:
                    close()
                except Exception as exc:  # noqa: BLE001 - close the rest first; the first failure is reported
                    closing_failure = closing_failure or exc
            if failure is None and closing_failure is not None:
                raise closing_failure
        if failure is None:
            summary = build_summary(bench, status, elapsed)
        else:
            summary = error_summary(bench, elapsed, failure)
        wall = time.monotonic() - t_wall0
        if out_dir is not None:
            write_json(out_dir / "summary.json", summary)
            write_run_info(out_dir, wall, elapsed, started_at)
        skipped: str | None = None
        interrupted_plotting = False
        if out_dir is not None and plots and status == "complete":
            if not plots_available():
                skipped = PLOTS_SKIPPED
            else:
                interrupted_plotting = draw_plots(out_dir, caught if handle_signals else None)
                if interrupted_plotting:
                    # stopped, and said so: the run's files stay, its summary says it did not finish
                    status = summary["status"] = "interrupted"
                    summary["notes"] = [*summary.get("notes", []), "interrupted while drawing the plots"]
                    write_json(out_dir / "summary.json", summary)
        if caught and status == "complete" and out_dir is not None:
            # the signal came after the last simulated second, while the files were written
            status = summary["status"] = "interrupted"
            write_json(out_dir / "summary.json", summary)
    finally:
        for sig, h in old_handlers.items():
            signal.signal(sig, h)
        if debuggers is not None:
            debuggers.finished(0 if status == "complete" else 1)
    if failure is not None:
        raise run_failed(bench, elapsed, failure, out_dir) from failure
    if caught:
        raise Interrupted(caught[0], at_s=elapsed / PS_PER_S, out_dir=out_dir, while_plotting=interrupted_plotting)
    return RunResult(summary, out_dir, wall, skipped)


def write_run_info(out_dir: Path, wall_s: float, elapsed_ps: int, started_at: str, **extra: Any) -> None:
    """``run_info.json``: the wall-clock facts of a run (they never go in summary.json, which
    depends on the scenario and its seed alone), then the keys of ``extra`` (what replay and
    serve add: ``replay_of``, ``serve``). One writer for run, replay and serve."""
    write_json(out_dir / "run_info.json", {
        "wall_s": round(wall_s, 3),
        "realtime_factor": round((elapsed_ps / PS_PER_S) / wall_s, 2) if wall_s > 0 else None,
        "insfil_version": __version__,
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "started_at": started_at,
        **extra,
    })


def draw_plots(out_dir: Path, caught: list[int] | None = None) -> bool:
    """Draw the run's plots into ``out_dir`` (nothing without matplotlib); with ``caught``
    (signals handled), a SIGINT or SIGTERM stops the drawing (recorded in ``caught``).
    Returns True when a signal stopped it. One drawer for run, replay and serve."""
    if caught is None:
        plot_mod.write_plots(out_dir)
        return False
    if caught:
        return True  # the signal came while the files were written: draw nothing

    def on_signal(signum: int, _frame: object) -> None:
        caught.append(signum)
        raise _PlotsInterrupted

    old = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        plot_mod.write_plots(out_dir)
    except _PlotsInterrupted:
        return True
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
    return bool(caught)


def run_scenario(
    source: str | Path | dict,
    overrides: Sequence[str] = (),
    *,
    seed: int | None = None,
    out_dir: str | Path | None = None,
) -> RunResult:
    """Load a scenario (file, bundled name or dict), apply ``--set`` style overrides, run it."""
    scenario = load_scenario(source, overrides, seed=seed)
    return execute(scenario, Path(out_dir) if out_dir is not None else None, plots=False)

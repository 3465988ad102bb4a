"""The bench's time series: its metrics streamed into CSV files as the run goes.

:func:`attach_timeseries` subscribes one writer per file to the bench's observers
(``sync.listeners``, ``start_latency.listeners``, ``second_listeners``,
``gps.fix_listeners``, ``ekf_metrics.step_listeners``); the files and their columns are
docs/CONTRACT.md's ``timeseries/``. Nothing here changes what the bench computes.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from emulator.hw.gps import GpsFix
from emulator.metrics import position_nees, true_filter_parameters
from emulator.sim.time import PS_PER_S, PS_PER_US
from firmware_model.inertial import SetRecord
from firmware_model.nav.firmware import AssignedSet

if TYPE_CHECKING:  # pragma: no cover - typing only (the bench knows nothing of its outputs)
    from emulator.bench import Bench
    from emulator.outputs.timeseries import TimeSeries

__all__ = ["attach_timeseries"]


def attach_timeseries(bench: Bench, series: TimeSeries) -> None:
    """Stream ``bench``'s metrics into ``series``: sync.csv (each joined set), latency.csv
    (each start latency), link_cpu.csv (each simulated second), gps.csv (each fix) and,
    with the filter, ekf.csv (each step). Call it before the bench starts."""
    _stream_sync(bench, series)
    _stream_latency(bench, series)
    _stream_link_cpu(bench, series)
    _stream_gps(bench, series)
    if bench.ekf_metrics is not None:
        _stream_ekf(bench, series)


def _stream_sync(bench: Bench, series: TimeSeries) -> None:
    sync_csv = series.open(
        "sync",
        ["sequence", "cycle", "set_index", "flags", "true_s", "assigned_s",
         "error_us_ch0", "error_us_ch1", "error_us_ch2", "error_us_ch3"],
        decimate=True,
    )

    def on_join(t: SetRecord, a: AssignedSet, errs: tuple[float, ...]) -> None:
        sync_csv.write([t.sequence, t.frame.cycle, t.frame.set_index, int(t.frame.flags),
                        t.centroids_ps[0] / PS_PER_S, a.assigned_ps[0] / PS_PER_S, *errs])

    bench.sync.listeners.append(on_join)


def _stream_latency(bench: Bench, series: TimeSeries) -> None:
    latency_csv = series.open("latency", ["t_s", "latency_us"])

    def on_latency(t_start_ps: int, latency_us: float) -> None:
        latency_csv.write([t_start_ps / PS_PER_S, latency_us])

    bench.start_latency.listeners.append(on_latency)


def _stream_link_cpu(bench: Bench, series: TimeSeries) -> None:
    per_second = series.open(
        "link_cpu",
        ["t_s", "frames_received", "sets_lost", "frames_crc_failed", "framing_errors", "nmea_rejected",
         "nav_cpu_load_percent", "nav_max_irq_latency_us", "inertial_cpu_load_percent"],
    )
    last = {"t": 0, "nav_busy": 0, "inertial_busy": 0}
    core = bench.nav_core

    def nav_figures() -> tuple:
        """(sets received, lost, CRC failed, link framing errors, NMEA rejected, busy CCLK
        cycles, worst IRQ latency in us) of the navigation board: the model's, or the
        core's (its firmware's counters from RAM; empty where the image has none)."""
        if core is None:
            c = bench.nav.counters
            return (c.sets_received, c.sets_lost, c.frames_crc_failed, bench.nav_link_uart.framing_errors,
                    c.nmea_rejected, bench.nav_cpu.busy_cycles, bench.nav_cpu.max_latency_ps / PS_PER_US)
        fw = core.firmware_counters() or {}
        return (fw.get("sets_received"), fw.get("sets_lost"), fw.get("frames_crc_failed"),
                core.link_receiver_errors()[0], fw.get("nmea_rejected"), core.busy_cycles(),
                core.max_irq_latency_us())

    def each_second(t_ps: int) -> None:
        dt = t_ps - last["t"]
        if dt <= 0:
            return
        received, lost, crc, nav_fe, rejected, nav_busy_total, worst_us = nav_figures()
        nav_cycles = bench.cclk.cycles_at(t_ps) - bench.cclk.cycles_at(last["t"])
        mc_cycles = bench.machine.cycles_at(t_ps) - bench.machine.cycles_at(last["t"])
        nav_busy = nav_busy_total - last["nav_busy"]
        in_busy = bench.inertial.cpu.busy_cycles - last["inertial_busy"]
        per_second.write([
            t_ps / PS_PER_S, received, lost, crc, nav_fe + bench.inertial_serial.framing_errors, rejected,
            100.0 * nav_busy / nav_cycles if nav_cycles else 0.0, worst_us,
            100.0 * in_busy / mc_cycles if mc_cycles else 0.0,
        ])
        last.update(t=t_ps, nav_busy=nav_busy_total, inertial_busy=bench.inertial.cpu.busy_cycles)

    bench.second_listeners.append(each_second)


def _stream_gps(bench: Bench, series: TimeSeries) -> None:
    gps_csv = series.open(
        "gps",
        ["epoch", "t_s", "valid", "north_m", "east_m", "speed_mps", "course_deg",
         "true_north_m", "true_east_m", "true_speed_mps", "true_course_deg", "pps_t_s"],
    )

    def on_fix(f: GpsFix) -> None:
        gps_csv.write([f.epoch, f.epoch_ps / PS_PER_S, f.valid, f.north_m, f.east_m, f.speed_mps,
                       f.course_deg, f.true_north_m, f.true_east_m, f.true_speed_mps, f.true_course_deg,
                       None if f.pps_ps is None else f.pps_ps / PS_PER_S])

    bench.gps.fix_listeners.append(on_fix)


def _stream_ekf(bench: Bench, series: TimeSeries) -> None:
    assert bench.ekf_metrics is not None
    ekf_csv = series.open(
        "ekf",
        ["t_s", "north_m", "east_m", "speed_mps", "course_deg", "float_north_m", "float_east_m",
         "float_speed_mps", "float_course_deg", "true_north_m", "true_east_m", "true_speed_mps",
         "true_course_deg", "position_error_m", "sigma_north_m", "sigma_east_m",
         "param_names", "params", "param_sigmas", "position_nees", "true_params"],
        decimate=True,
    )

    def on_step(t: float, truth, fixed, ref, err: float) -> None:  # noqa: ANN001
        cov = fixed.covariance
        ekf_csv.write([
            t, fixed.north_m, fixed.east_m, fixed.speed_mps, math.degrees(fixed.course_rad) % 360,
            ref.north_m, ref.east_m, ref.speed_mps, math.degrees(ref.course_rad) % 360,
            truth.north_m, truth.east_m, truth.speed_mps, math.degrees(truth.course_rad) % 360, err,
            math.sqrt(max(cov[0, 0], 0.0)), math.sqrt(max(cov[1, 1], 0.0)),
            " ".join(fixed.state_names[4:]),
            " ".join(f"{v:.9g}" for v in fixed.state[4:]),
            " ".join(f"{math.sqrt(max(cov[i, i], 0.0)):.6g}" for i in range(4, len(fixed.state))),
            position_nees(fixed.north_m - truth.north_m, fixed.east_m - truth.east_m, cov),
            " ".join(f"{v:.9g}" for v in true_filter_parameters(bench.front_end, bench.scenario.ekf.model, t)),
        ])

    bench.ekf_metrics.step_listeners.append(on_step)

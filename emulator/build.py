"""Scenario to configuration: what each part of the bench is built with, from a scenario.

Pure translations of the scenario's tables into the parts' own configurations (clocks,
trajectory, sensors and their per-seed truth, the ADC's wiring, the GPS receiver, the
filter, both firmwares' build-time configurations). :class:`emulator.bench.Bench` calls
them to wire the boards; the sweep, the NMEA log and the navigation firmware's
configuration block (emulator.config.navconfig) call them to compute the same values without a
bench. Nothing here runs or schedules anything.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from fractions import Fraction
from typing import TypedDict

import numpy as np

from emulator.config.schema import InertialBoard, Scenario, firmware_guard_machine_cycles
from emulator.errors import BenchConfigError
from emulator.firmware import CodeImage, InertialConfigBlock, configure_inertial, load_inertial_image
from emulator.hw import sensors as sensors_mod
from emulator.hw import vehicle as veh
from emulator.hw.ad7739 import RANGE_FULL_SCALE_AT_2V5, conversion_cycles
from emulator.hw.gps import GpsConfig
from emulator.hw.uart import BaudGenerator
from emulator.sim.clock import CrystalCut, QuartzClock, TemperatureProfile
from emulator.sim.time import PS_PER_S, PS_PER_US, seconds
from firmware_model.ekf.model import EkfConfig
from firmware_model.inertial import InertialFirmwareConfig, nominal_window_offsets_ps
from firmware_model.nav.firmware import NavFirmwareConfig
from firmware_model.nav.filter import NominalWarmup, SensorScaling
from protocol.inertial import FRAME_LENGTH

GPS_UART_HZ = 1_843_200  # the receiver's UART clock (a TCXO); divides to every NMEA baud
#: AD7739 channel setup RNG2..0 for each scenario range name (2.5 V reference)
ADC_RANGE_BITS = {
    "bipolar-1.25": 0b000, "unipolar-1.25": 0b001, "bipolar-0.625": 0b010,
    "unipolar-0.625": 0b011, "bipolar-2.5": 0b100, "unipolar-2.5": 0b101,
}



def make_clock(name: str, cfg, board_temperature: TemperatureProfile, rng: np.random.Generator) -> QuartzClock:
    """A crystal from a [clocks.X] table."""
    temp = cfg.temperature_c
    if temp == "board":
        profile = board_temperature
    else:
        profile = TemperatureProfile(temp if isinstance(temp, (int, float)) else list(temp))
    phase_draw = float(rng.random())  # drawn always, so 'random' or not leaves wander alone
    phase = phase_draw if cfg.initial_phase == "random" else float(cfg.initial_phase)
    return QuartzClock(
        name,
        Fraction(cfg.nominal_hz).limit_denominator(1000),
        offset_ppm=cfg.ppm,
        cut=CrystalCut(cfg.cut, cut_angle_error_deg=cfg.cut_angle_error_deg),
        temperature=profile,
        aging_ppm_per_year=cfg.aging_ppm_per_year,
        wander_ppm_per_sqrt_s=cfg.wander_ppm_per_sqrt_s,
        rng=rng,
        initial_phase=Fraction(phase).limit_denominator(10**9) % 1,
    )


def lpc_divisors(pclk_hz: float, baud: int) -> tuple[int, int, int]:
    """DL, DIVADDVAL, MULVAL closest to ``baud`` (the LPC user manual's search, exhaustively)."""
    best = None
    for mul in range(1, 16):
        for div in range(0, mul):
            dl = round(pclk_hz / (16 * baud * (1 + div / mul)))
            if not 1 <= dl <= 0xFFFF:
                continue
            err = abs(pclk_hz / (16 * dl * (1 + div / mul)) / baud - 1)
            key = (round(err, 9), div, mul)
            if best is None or key < best[0]:
                best = (key, (dl, div, mul))
    assert best is not None
    return best[1]


def board_temperature(s: Scenario) -> TemperatureProfile:
    t = s.vehicle.temperature_c
    return TemperatureProfile(t if isinstance(t, (int, float)) else list(t))


def make_trajectory(s: Scenario) -> veh.Trajectory:
    v = s.vehicle
    if v.track == "stadium":
        return veh.stadium(
            straight_m=v.straight_m,
            radius_m=v.radius_m,
            direction="cw" if v.direction == "clockwise" else "ccw",
            speeds_mps=tuple(v.speeds_mps),
            start_delay_s=v.start_delay_s,
            max_accel_mps2=v.accel_mps2,
        )
    segs: list[object] = []
    for seg in v.segments:
        kind = type(seg).KIND
        if kind == "straight":
            segs.append(veh.Straight(seg.length_m, grade_rad=math.radians(v.grade_deg)))
        elif kind == "arc":
            segs.append(veh.Arc(seg.radius_m, math.radians(seg.angle_deg), seg.turn, grade_rad=math.radians(v.grade_deg)))
        elif kind == "stop":
            segs.append(veh.Stop(seg.duration_s))
        elif kind == "speed":
            segs.append(veh.SpeedChange(seg.speed_mps, max_accel_mps2=seg.accel_mps2))
    return veh.trajectory_from_segments(segs, start_course_rad=math.radians(v.heading_deg))


#: Per-seed truth distributions (fixed 2026-12-22 before any 20-seed run; HARDWARE.md
#: "Per-seed truth"): name -> (kind, a, b): "normal" mean a, σ b; "uniform" on [a, b].
SENSOR_TRUTH_DISTRIBUTIONS: dict[str, tuple[str, float, float]] = {
    "accel_bias": ("normal", 0.0, 50.0),          # mg per axis: zero g ±6 % of Vdd/2 = ±150 mg as 3σ [F]
    "accel_scale": ("normal", 0.0, 33333.0),      # ppm per axis: sensitivity ±10 % as 3σ [F]
    "accel_warmup_c1": ("uniform", 0.5, 3.0),     # mg [P]
    "accel_warmup_tau": ("uniform", 300.0, 1000.0),  # s [P]
    "gyro_bias": ("normal", 0.0, 0.3),            # °/s null of this unit, besides the turn-on draw [P]
    "gyro_scale": ("normal", 0.0, 33333.0),       # ppm: sensitivity ±10 % as 3σ [P]
    "gyro_warmup_c1": ("uniform", 0.1, 0.3),      # °/s [P: HARDWARE.md 0.1..0.3]
    "gyro_warmup_tau": ("uniform", 300.0, 1000.0),  # s [P: HARDWARE.md 300..1000]
}


class SensorTruth(TypedDict):
    """The [sensors] values one seed's parts have (:func:`draw_sensor_truth`)."""

    accel_bias: tuple[float, ...]  # mg per axis (3)
    accel_scale: tuple[float, ...]  # ppm per axis (3)
    accel_warmup_c1: float  # mg
    accel_warmup_tau: float  # s
    gyro_bias: float  # °/s
    gyro_scale: float  # ppm
    gyro_warmup_c1: float  # °/s
    gyro_warmup_tau: float  # s


def draw_sensor_truth(s: Scenario, rng: np.random.Generator) -> SensorTruth:
    """The [sensors] values this seed's parts have: each parameter listed in
    ``sensors.drawn`` drawn from :data:`SENSOR_TRUTH_DISTRIBUTIONS`, the others as given.

    Draws every parameter in a fixed order whatever the list, so pinning one does not
    change the others' values. Keys: accel_bias (mg, 3), accel_scale (ppm, 3),
    accel_warmup_c1 (mg), accel_warmup_tau (s), gyro_bias (°/s), gyro_scale (ppm),
    gyro_warmup_c1 (°/s), gyro_warmup_tau (s)."""
    a, g = s.sensors.accelerometer, s.sensors.gyro
    draws: dict[str, tuple[float, ...]] = {}
    for name, (kind, p1, p2) in SENSOR_TRUTH_DISTRIBUTIONS.items():
        size = 3 if name in ("accel_bias", "accel_scale") else 1
        draw = rng.normal(p1, p2, size) if kind == "normal" else rng.uniform(p1, p2, size)
        draws[name] = tuple(float(v) for v in draw)
    drawn = s.sensors.drawn

    def axes(name: str, given: tuple[float, ...]) -> tuple[float, ...]:
        return draws[name] if name in drawn else given

    def one(name: str, given: float) -> float:
        return draws[name][0] if name in drawn else given

    return SensorTruth(
        accel_bias=axes("accel_bias", tuple(a.bias_mg)), accel_scale=axes("accel_scale", tuple(a.scale_error_ppm)),
        accel_warmup_c1=one("accel_warmup_c1", a.warmup_c1_mg), accel_warmup_tau=one("accel_warmup_tau", a.warmup_tau_s),
        gyro_bias=one("gyro_bias", g.bias_dps), gyro_scale=one("gyro_scale", g.scale_error_ppm),
        gyro_warmup_c1=one("gyro_warmup_c1", g.warmup_c1_dps), gyro_warmup_tau=one("gyro_warmup_tau", g.warmup_tau_s),
    )


def make_front_end(s: Scenario, trajectory: veh.Trajectory, rng: np.random.Generator,
                   cross_axis_rng: np.random.Generator | None = None,
                   drift_rng: np.random.Generator | None = None,
                   truth_rng: np.random.Generator | None = None) -> sensors_mod.InertialFrontEnd:
    """The sensors as the scenario's [sensors] tables give them (the truth the filter estimates),
    with the parameters listed in ``sensors.drawn`` drawn from ``truth_rng``
    (:func:`draw_sensor_truth`).

    ``cross_axis_rng`` draws this part's cross-axis couplings, each uniform within
    ± ``sensors.accelerometer.cross_axis_pct`` (a stream of its own, so the noise is the
    same whatever the coupling)."""
    a = s.sensors.accelerometer
    g = s.sensors.gyro
    if s.sensors.drawn and truth_rng is None:
        raise BenchConfigError("sensors.drawn needs a random stream for the truth")
    t = draw_sensor_truth(s, truth_rng if truth_rng is not None else np.random.default_rng(0))
    cross = None
    if a.cross_axis_pct > 0:
        if cross_axis_rng is None:
            raise BenchConfigError("cross_axis_pct > 0 needs a random stream for the couplings")
        u = cross_axis_rng.uniform(-1.0, 1.0, size=(3, 3)) * (a.cross_axis_pct / 100.0)
        cross = tuple(tuple(0.0 if i == j else float(u[i, j]) for j in range(3)) for i in range(3))
    accel = sensors_mod.LIS3L02AS4(
        vdd_v=a.vdd_v,
        bias_g=tuple(b * 1e-3 + a.warmup_c2_mg * 1e-3 for b in t["accel_bias"]),
        scale_error=tuple(e * 1e-6 for e in t["accel_scale"]),
        noise_density_g_per_rthz=a.noise_ug_per_rthz * 1e-6,
        zero_g_tc_g_per_c=tuple(c * 1e-3 for c in a.tempco_bias_mg_per_c),
        sensitivity_tc_per_c=(a.tempco_scale_ppm_per_c * 1e-6,) * 3,
        reference_temp_c=a.reference_c,
        load_c_f=1.0 / (2 * math.pi * 110e3 * a.bandwidth_hz),
        warmup_tau_s=float(t["accel_warmup_tau"]),
        warmup_c1_g=(float(t["accel_warmup_c1"]) * 1e-3,) * 3,
        full_scale_g=a.full_scale_g,
        drift=sensors_mod.DriftProcess(
            bias_instability=a.bias_instability_mg * 1e-3, tau_min_s=min(a.bias_instability_tau_s),
            tau_max_s=max(a.bias_instability_tau_s), random_walk_per_sqrt_s=a.random_walk_mg_per_sqrt_s * 1e-3),
        **({"cross_axis": cross} if cross is not None else {}),
    )
    gyro_kwargs = dict(
        sensitivity_v_per_dps=g.sensitivity_mv_per_dps * 1e-3,
        bias_dps=float(t["gyro_bias"]) + g.warmup_c2_dps,
        scale_error=float(t["gyro_scale"]) * 1e-6,
        noise_density_dps_per_rthz=g.noise_dps_per_rthz,
        filter_c_f=1.0 / (2 * math.pi * 180e3 * g.bandwidth_hz),
        g_sensitivity_dps_per_g=(g.g_sensitivity_dps_per_g,) * 3,
        null_tc_dps_per_c=g.tempco_dps_per_c,
        reference_temp_c=g.reference_c,
        turn_on_sigma_dps=g.turn_on_sigma_dps,
        warmup_tau_s=float(t["gyro_warmup_tau"]),
        mounting="+z" if g.mounting_sign > 0 else "-z",
        warmup_c1_dps=float(t["gyro_warmup_c1"]),
        null_v=g.null_v,
        range_dps=g.range_dps,
        drift=sensors_mod.DriftProcess(
            bias_instability=g.bias_instability_dps, tau_min_s=min(g.bias_instability_tau_s),
            tau_max_s=max(g.bias_instability_tau_s), random_walk_per_sqrt_s=g.rate_random_walk_dps_per_sqrt_s),
    )
    gyro = sensors_mod.ADXRS150(**gyro_kwargs)
    mis = s.vehicle.misalignment_deg
    roll, pitch, yaw = (tuple(mis) + (0.0, 0.0, 0.0))[:3]  # the schema's order: roll, pitch, yaw
    install = veh.BoardInstallation(
        yaw_misalignment_rad=math.radians(yaw),
        pitch_misalignment_rad=math.radians(pitch),
        roll_misalignment_rad=math.radians(roll),
        temperature=board_temperature(s),
    )
    v = s.vehicle
    harmonics = range(1, v.vibration_harmonics + 1)
    vibration = sensors_mod.EngineVibration(
        idle_rpm=v.engine_idle_rpm, rpm_per_mps=v.engine_rpm_per_mps, cylinders=4,
        accel_g=tuple(tuple(a / k for a in v.vibration_g) for k in harmonics),
        gyro_dps=tuple(v.vibration_gyro_dps / k for k in harmonics),
    )
    return sensors_mod.InertialFrontEnd(trajectory, rng, accelerometer=accel, gyro=gyro, installation=install,
                                        drift_rng=drift_rng, vibration=vibration)


def firmware_scaling(s: Scenario) -> SensorScaling:
    """How the navigation firmware turns codes into units: built for the board as the
    scenario wires it (the FS pin's nominal Vdd/5 or Vdd/15 per g at 3.3 V, the ranges of
    the channels carried as ax and yaw rate), at nominal values (not the parts' errors,
    which are the truth the filter estimates)."""
    a = s.adc
    ax_fs, ax_bipolar = RANGE_FULL_SCALE_AT_2V5[ADC_RANGE_BITS[a.ranges[0]]]
    yaw_fs, yaw_bipolar = RANGE_FULL_SCALE_AT_2V5[ADC_RANGE_BITS[a.ranges[3]]]
    return SensorScaling(
        accel_range_v=ax_fs, accel_v_per_g=3.3 / (5 if s.sensors.accelerometer.full_scale_g == 2 else 15),
        gyro_range_v=yaw_fs, accel_bipolar=ax_bipolar, gyro_bipolar=yaw_bipolar,
    )


#: adc.inputs names: the front-end's signal on each
ADC_INPUT_SIGNALS = {"accel-x": 0, "accel-y": 1, "accel-z": 2, "gyro": 3, "gyro-temperature": 4}


def adc_wiring(s: Scenario, front_end: sensors_mod.InertialFrontEnd) -> Callable[[int, int, int], float]:
    """What each AD7739 channel measures: channel ``adc.channels[k]`` reads the signal
    ``adc.inputs[k]``; a channel wired to nothing reads 0 V. The bundled wiring (channel n
    reads signal n) is the front-end itself."""
    wiring = {ch: ADC_INPUT_SIGNALS[name] for ch, name in zip(s.adc.channels, s.adc.inputs)}
    if all(ch == sig for ch, sig in wiring.items()):
        return front_end.mean_input_v
    mean = front_end.mean_input_v

    def wired(channel: int, t_start_ps: int, t_end_ps: int) -> float:
        signal = wiring.get(channel)
        return 0.0 if signal is None else mean(signal, t_start_ps, t_end_ps)

    return wired


def inertial_image(s: Scenario, cfg: InertialFirmwareConfig) -> CodeImage:
    """The image ``inertial_board.firmware`` names, its configuration block (if it has the
    bundled firmware's) set from the scenario as the model's configuration is."""
    block = InertialConfigBlock(
        single_sync=cfg.sync_mode == "single",
        sets_per_cycle=cfg.sets_per_cycle,
        ticks_per_set=cfg.ticks_per_set,
        tick_machine_cycles=cfg.timer_tick_machine_cycles,
        guard_machine_cycles=firmware_guard_machine_cycles(s),
        channels=cfg.channels,
        ranges=cfg.ranges,
        chop=cfg.chop,
        fw=cfg.fw,
        rdyfn=cfg.rdyfn,
        resolution_bits=cfg.resolution_bits,
        clamp=cfg.clamp,
    )
    return configure_inertial(load_inertial_image(s.inertial_board.firmware), block)


def gps_config(s: Scenario) -> GpsConfig:
    """The receiver's configuration from the scenario's [gps] table."""
    g = s.gps
    return GpsConfig(
        start_utc=g.start_utc, latency_min_ms=g.latency_min_ms, latency_max_ms=g.latency_max_ms,
        sentences=tuple(g.sentences), talker=g.talker, pps_width_ms=g.pps_width_ms,
        pps_jitter_ns=g.pps_jitter_ns, position_noise_m=g.position_noise_m,
        gauss_markov_sigma_m=g.gauss_markov_sigma_m, gauss_markov_tau_s=g.gauss_markov_tau_s,
        speed_noise_mps=g.speed_noise_mps, course_noise_deg=g.course_noise_deg,
        min_speed_for_course_mps=g.min_speed_for_course_mps, static_hold=g.static_hold,
        velocity_lag_s=g.velocity_lag_s, outages=tuple(tuple(o) for o in g.outages),
        pps_during_outage=g.pps_during_outage, satellites=g.satellites, hdop=g.hdop,
        course_from_velocity=g.course_from_velocity, gauss_markov_stationary_start=g.gauss_markov_stationary_start,
        sky=g.sky, sky_sigma_sats=g.sky_sigma_sats, sky_tau_s=g.sky_tau_s, urban_sats_lost=g.urban_sats_lost,
        urban_margin_s=g.urban_margin_s,
    )


def ekf_config(s: Scenario) -> EkfConfig:
    """The filter's build-time configuration from the scenario's [ekf] table.

    Only [ekf] keys reach the filter: the firmware cannot know the sensors' true errors
    (the [sensors] tables are the truth). R_θ is ``sigma_course_deg``² plus, with
    ``course_velocity_noise`` (the default, for a receiver whose course is its velocity
    vector's direction), (σ_v / max(v, floor))²; ``v_min_mps`` is the speed
    below which the course is not fused. The exponential model's prior is the warm-up the
    firmware is built to expect: the [ekf] keys ``warmup_accel_c1_mg``,
    ``warmup_accel_tau_s``, ``warmup_gyro_c1_dps``, ``warmup_gyro_tau_s``, whose defaults
    are :class:`firmware_model.nav.filter.NominalWarmup`'s (HARDWARE.md mid-values).
    """
    e = s.ekf
    nominal = NominalWarmup()
    acc_c1_mps2 = e.warmup_accel_c1_mg * 1e-3 * 9.80665
    acc_tau = e.warmup_accel_tau_s
    gyro_c1_rps = math.radians(e.warmup_gyro_c1_dps)
    gyro_tau = e.warmup_gyro_tau_s
    frac = nominal.amplitude_sigma_fraction
    floor = min(1.0, max(e.v_min_mps, 0.1))
    return EkfConfig(
        model=e.model,
        accel_noise_mps2=e.sigma_accel_mps2,
        gyro_noise_rps=math.radians(e.sigma_gyro_dps),
        accel_bias_rw_mps2_per_sqrt_s=e.sigma_accel_bias_mps2,
        gyro_bias_rw_rps_per_sqrt_s=math.radians(e.sigma_gyro_bias_dps),
        accel_scale_rw_per_sqrt_s=e.sigma_scale,
        gyro_scale_rw_per_sqrt_s=e.sigma_scale,
        init_position_sigma_m=e.init_sigma_pos_m,
        init_speed_sigma_mps=e.init_sigma_speed_mps,
        init_course_sigma_rad=math.radians(e.init_sigma_heading_deg),
        gps_position_sigma_m=e.sigma_pos_m,
        gps_speed_sigma_mps=e.sigma_speed_mps,
        gps_course_sigma_rad=math.radians(e.sigma_course_deg),
        course_velocity_noise=e.course_velocity_noise,
        position_fusion_interval_s=e.position_fusion_interval_s,
        course_min_speed_mps=max(e.v_min_mps, floor),
        course_speed_floor_mps=floor,
        gate_sigma=e.gate_sigma,
        delay_compensation=e.delay_compensation,
        accel_exp_amp0_mps2=acc_c1_mps2 if acc_c1_mps2 != 0.0 else 1e-6,
        gyro_exp_amp0_rps=gyro_c1_rps if gyro_c1_rps != 0.0 else 1e-7,
        init_accel_exp_amp_sigma_mps2=max(abs(acc_c1_mps2) * frac, 1e-5),
        init_gyro_exp_amp_sigma_rps=max(abs(gyro_c1_rps) * frac, 1e-6),
        accel_exp_time_const_s=acc_tau,
        gyro_exp_time_const_s=gyro_tau,
        init_exp_eta_sigma=nominal.eta_sigma,
        midpoint_position=True,
    )



# --------------------------------------------------------------------------- the firmwares' build-time configuration


def inertial_firmware_config(s: Scenario) -> InertialFirmwareConfig:
    """The inertial firmware's build-time configuration from [inertial_board], [adc], [sync]."""
    ib = s.inertial_board
    rng_bits = tuple(ADC_RANGE_BITS[r] for r in s.adc.ranges)
    if len(rng_bits) < 4:
        raise BenchConfigError(f"the inertial firmware reads four channels; adc.ranges has {len(rng_bits)}")
    return InertialFirmwareConfig(
        sync_mode=s.sync.mode,
        sets_per_cycle=ib.sets_per_cycle,
        timer_tick_machine_cycles=ib.timer_tick_machine_cycles,
        ticks_per_set=ib.ticks_per_set,
        free_run_guard_ps=seconds(s.sync.free_run_guard_ms / 1000, "nearest"),
        mid_cycle_rule=s.sync.mid_cycle_rule,
        irq_entry_min_machine_cycles=ib.irq_entry_min_machine_cycles,
        irq_entry_max_machine_cycles=ib.irq_entry_max_machine_cycles,
        spi_machine_cycles_per_bit=ib.spi_machine_cycles_per_bit,
        start_isr_machine_cycles=ib.start_isr_machine_cycles,
        set_overhead_machine_cycles=ib.set_overhead_machine_cycles,
        tx_isr_machine_cycles=ib.tx_isr_machine_cycles,
        fw=s.adc.fw, chop=s.adc.chop, ranges=rng_bits[:4],  # type: ignore[arg-type]
        channels=tuple(s.adc.channels),  # type: ignore[arg-type]
        rdyfn=s.adc.rdyfn, clamp=s.adc.clamp, resolution_bits=s.adc.resolution_bits,
    )


#: CCLK cycles from the first instruction of the navigation firmware's PPS handler (the
#: FIQ body) to its write of the start character into UART1's THR: the handler reads the
#: capture (T1CR0), and per sync mode stores START_CHAR; the model's figure for those few
#: instructions and their APB accesses [P]. Not a scenario key: the bundled firmware's
#: handler does this work first, and the start latency's nominal value (L_nom,
#: :func:`nav_firmware_config`) counts it.
NAV_START_WRITE_CYCLES = 20


def nav_fiq_entry_cycles(s: Scenario) -> int:
    """The navigation CPU's FIQ entry (CCLK cycles): half the scenario's IRQ entry
    (``nav.irq_entry_cycles``), rounded down. The FIQ's own banked r8-r14 spare the
    register saves an IRQ entry makes, and its vector is the last of the table, so the
    handler needs no branch [P]."""
    return max(0, s.nav.irq_entry_cycles // 2)


#: Machine cycles the bundled C inertial firmware (firmware/images/inertial.ihx) takes longer
#: than the model with its default cost constants from a set's first sample to its frame's
#: last stop bit: its /RDY handler in C, the frame and its CRC (docs/firmware.md, "The
#: pps-timestamp mode"). Measured on the MCS-51 core: 671.1 on stadium_paper and 670.6 on
#: sync_drift (20 s, the mean over 200 sets); tests/test_inertial_core.py measures it again.
#: The pps-timestamp pipeline delay of a run with ``inertial_board.firmware = "bundled"``
#: uses it; an image given by path is timed by the model's constants (set them for it).
BUNDLED_INERTIAL_PIPELINE_EXTRA_MACHINE_CYCLES = 671


def nav_firmware_config(s: Scenario, inertial_cfg: InertialFirmwareConfig, *, cclk_hz: Fraction,
                        machine_hz: Fraction, adc_mclk_hz: Fraction, inertial_baud: BaudGenerator,
                        nav_link_baud: BaudGenerator) -> NavFirmwareConfig:
    """The navigation firmware's build-time configuration: [nav] and [sync] keys, and what
    the firmware is built to know of the inertial board and the link at nominal clocks
    (``cclk_hz`` the navigation CPU's, ``machine_hz`` the inertial MCU's machine cycle,
    ``adc_mclk_hz`` the AD7739's master clock): the set period, the sampling windows'
    offsets, the nominal start latency and the pipeline delay (derivations inline)."""
    ib = s.inertial_board
    bit = Fraction(PS_PER_S) / nav_link_baud.nominal_baud
    tick_rx = Fraction(PS_PER_S) / (16 * inertial_baud.nominal_baud)
    mean_entry_mc = Fraction(ib.irq_entry_min_machine_cycles + ib.irq_entry_max_machine_cycles, 2)
    fiq_entry = nav_fiq_entry_cycles(s)
    start_write_cycles = NAV_START_WRITE_CYCLES
    # L_nom = FIQ entry + the handler's cycles to the THR write + mean wait for the bit clock
    # (half a bit) + 9.5 bits to mid-stop + mean detection delay (half a tick) + the inertial
    # serial interrupt's mean entry
    l_nom = (
        Fraction(fiq_entry + start_write_cycles) / cclk_hz * PS_PER_S
        + bit / 2
        + bit * Fraction(19, 2)
        + tick_rx / 2
        + mean_entry_mc / machine_hz * PS_PER_S
    )
    if s.sync.start_latency_nominal_us is not None:
        l_nom = Fraction(s.sync.start_latency_nominal_us) * PS_PER_US
    offsets = nominal_window_offsets_ps(inertial_cfg, machine_hz, adc_mclk_hz)
    period = Fraction(inertial_cfg.set_period_machine_cycles) / machine_hz * PS_PER_S
    timer_entry = mean_entry_mc / machine_hz * PS_PER_S
    # pps-timestamp: from a set's first instruction to the nav receive handler of its last byte
    cfg = inertial_cfg
    spb = cfg.spi_machine_cycles_per_bit
    overhead = cfg.set_overhead_machine_cycles
    entry_mc = mean_entry_mc
    if ib.firmware == "bundled":
        # the C firmware's own time, which the model's cost constants do not set: the model's
        # with their defaults, and the C firmware's extra as measured on the core
        d = InertialBoard()
        spb = d.spi_machine_cycles_per_bit
        entry_mc = Fraction(d.irq_entry_min_machine_cycles + d.irq_entry_max_machine_cycles, 2)
        overhead = d.set_overhead_machine_cycles + BUNDLED_INERTIAL_PIPELINE_EXTRA_MACHINE_CYCLES
    conv = Fraction(conversion_cycles(cfg.chop, cfg.fw)) / adc_mclk_hz * PS_PER_S
    width = 3 if cfg.resolution_bits == 24 else 2
    mc = Fraction(PS_PER_S) / machine_hz
    # SPI bits after the last conversion: RDYFN = 1, every data register; RDYFN = 0, the
    # status and the last channel's (the others were read while later ones converted)
    reads_after_last = len(cfg.channels) * 8 * (1 + width) if cfg.rdyfn else 16 + 8 * (1 + width)
    inertial_part = (
        16 * spb * mc + Fraction(1, 2) / adc_mclk_hz * PS_PER_S
        + len(cfg.channels) * conv
        + entry_mc * mc
        + (reads_after_last + 32) * spb * mc
        + overhead * mc
    )
    link_part = bit / 2 + (FRAME_LENGTH - 1) * 10 * bit + bit * Fraction(19, 2) + tick_rx / 2
    nav_part = Fraction(s.nav.irq_entry_cycles) / cclk_hz * PS_PER_S
    pipeline = inertial_part + link_part + nav_part
    return NavFirmwareConfig(
        sync_mode=s.sync.mode,
        irq_entry_cycles=s.nav.irq_entry_cycles,
        fiq_entry_cycles=fiq_entry,
        pps_handler_cycles=s.nav.pps_handler_cycles,
        start_write_cycles=start_write_cycles,
        uart_rx_handler_cycles=s.nav.uart_rx_handler_cycles,
        uart_rx_cycles_per_byte=s.nav.uart_rx_cycles_per_byte,
        nmea_cycles_per_byte=s.nav.nmea_cycles_per_byte,
        frame_handler_cycles=s.nav.frame_handler_cycles,
        host_tx_cycles_per_byte=s.nav.host_tx_cycles_per_byte,
        set_period_ps=round(period),
        sets_per_cycle=ib.sets_per_cycle,
        guard_ps=inertial_cfg.free_run_guard_ps,
        start_latency_nominal_ps=round(l_nom),
        timer_entry_nominal_ps=round(timer_entry),
        window_offsets_ps=offsets,  # type: ignore[arg-type]
        pipeline_delay_ps=round(pipeline),
        start_utc=s.gps.start_utc,
    )

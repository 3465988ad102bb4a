"""Analog front-ends: volts per unit, each error at its configured size, filtered noise statistics.

The noise figures are derived here in the frequency domain (PSD times the window's
|sinc|², integrated numerically), independently of the module's time-domain closed form.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate, signal, stats

from emulator.hw.errors import (
    HardwareError,
    HardwareTypeError,
    SamplingWindowError,
    SensorChannelError,
    SensorConfigError,
)
from emulator.hw.sensors import (
    ADXRS150,
    LIS3L02AS4,
    InertialFrontEnd,
    dps_to_volts,
    g_to_volts,
    volts_to_celsius,
    volts_to_dps,
    volts_to_g,
    window_mean_noise_std,
)
from emulator.hw.vehicle import (
    BoardInstallation,
    SpeedChange,
    Straight,
    stadium,
    stationary,
    trajectory_from_segments,
)
from emulator.sim.clock import TemperatureProfile

G0 = 9.80665
PS = 10**12
MS = 10**9
V_PER_G = 3.3 / 5  # 0.66 V/g at the nominal 3.3 V supply
V_PER_DPS = 0.0125


def quiet(**changes: object) -> tuple[LIS3L02AS4, ADXRS150]:
    """Ideal sensors without noise, for exact checks of the systematic terms."""
    acc = dataclasses.replace(LIS3L02AS4.ideal(), noise_density_g_per_rthz=0.0)
    gyr = dataclasses.replace(ADXRS150.ideal(), noise_density_dps_per_rthz=0.0)
    acc_changes = {k[4:]: v for k, v in changes.items() if k.startswith("acc_")}
    gyr_changes = {k[4:]: v for k, v in changes.items() if k.startswith("gyr_")}
    return dataclasses.replace(acc, **acc_changes), dataclasses.replace(gyr, **gyr_changes)  # type: ignore[arg-type]


def front_end(traj: object = None, seed: int = 7, installation: BoardInstallation | None = None,
              power_on_s: float = 0.0, **changes: object) -> InertialFrontEnd:
    acc, gyr = quiet(**changes)
    return InertialFrontEnd(stationary() if traj is None else traj, np.random.default_rng(seed),  # type: ignore[arg-type]
                            accelerometer=acc, gyro=gyr, installation=installation, power_on_s=power_on_s)


# --------------------------------------------------------------------------- nominal scale


def test_level_board_at_rest_reads_minus_one_g_on_the_down_axis() -> None:
    fe = front_end()
    v = [fe.noise_free_input_v(ch, 12.0) for ch in range(4)]
    assert v[0] == 0.0 and v[1] == 0.0 and v[3] == 0.0
    assert v[2] == pytest.approx(-V_PER_G, rel=1e-15)  # the z axis points down: -1 g, -0.66 V
    assert volts_to_g(v[2]) == pytest.approx(-1.0)
    assert [fe.true_value(ch, 12.0) for ch in range(4)] == [0.0, 0.0, -1.0, 0.0]
    # The temperature channel: 25 °C = 298.15 K gives the 2.50 V of the TEMP pin, 0 V against the reference.
    assert fe.noise_free_input_v(4, 12.0) == pytest.approx(0.0, abs=1e-15)
    assert fe.mean_input_v(4, 0, MS) == pytest.approx(0.0, abs=1e-15)


def test_unit_helpers_invert_each_other() -> None:
    assert g_to_volts(1.0) == pytest.approx(0.66)
    assert volts_to_g(g_to_volts(-1.7)) == pytest.approx(-1.7)
    assert dps_to_volts(100.0) == pytest.approx(1.25)
    assert volts_to_dps(dps_to_volts(-33.0)) == pytest.approx(-33.0)
    assert volts_to_celsius(8.4e-3 * 10.0) == pytest.approx(35.0)


@pytest.mark.parametrize("direction, sign", [("cw", 1.0), ("ccw", -1.0)])
def test_on_the_stadium_bend_the_gyro_reads_v_over_r_and_ay_v2_over_r(direction: str, sign: float) -> None:
    traj = stadium(direction=direction, speeds_mps=(10.0,), hold_s=1000.0)  # type: ignore[arg-type]
    fe = front_end(traj)
    t = np.arange(40.0, 120.0, 0.1)
    states = traj.states(t)
    on_bend = (states.curvature_per_m != 0) & (traj.states(t - 0.01).curvature_per_m != 0)
    assert on_bend.sum() > 300
    rate_dps = math.degrees(10.0 / 36.5)  # 15.7 °/s
    lat_g = 100.0 / 36.5 / G0  # 0.279 g
    for ti in t[on_bend][::25]:
        assert volts_to_dps(fe.noise_free_input_v(3, float(ti))) == pytest.approx(sign * rate_dps, rel=1e-12)
        assert volts_to_g(fe.noise_free_input_v(1, float(ti))) == pytest.approx(sign * lat_g, rel=1e-12)
        assert volts_to_g(fe.noise_free_input_v(0, float(ti))) == pytest.approx(0.0, abs=1e-12)
        assert fe.true_value(3, float(ti)) == pytest.approx(sign * rate_dps, rel=1e-12)


def test_the_output_filter_is_a_delay_of_rc_for_vehicle_dynamics() -> None:
    traj = trajectory_from_segments([SpeedChange(10.0, 1.0, 0.5), Straight(1000.0)])
    fe = front_end(traj)
    rc = 110e3 * 10e-9  # 1.1 ms: the accelerometer's 144.7 Hz output pole
    # Simulate the RC filter itself on the forward specific force, in 10 µs steps, exactly (ZOH).
    dt = 1e-5
    t = np.arange(0.0, 14.0, dt)
    x = traj.states(t).accel_mps2 / G0
    alpha = math.exp(-dt / rc)
    y = signal.lfilter([1 - alpha], [1, -alpha], x)  # first order: y' = (x - y)/RC, sampled
    for ti in (2.0, 3.5, 6.0, 9.0, 11.0, 13.0):
        k = int(round(ti / dt))
        # The ZOH simulation lags by dt/2 more than the continuous filter.
        expected = float(np.interp(t[k] - dt / 2, t, y)) if k else 0.0
        assert volts_to_g(fe.noise_free_input_v(0, float(t[k]))) == pytest.approx(expected, abs=2e-7)


# --------------------------------------------------------------------------- noise


def frequency_domain_sigma(density: float, fc: float, window_s: float) -> float:
    """σ of a window mean: ∫ n²/(1+(f/fc)²) · sinc²(π f W) df over f >= 0 (one-sided)."""

    def integrand(f: float) -> float:
        x = math.pi * f * window_s
        sinc = 1.0 if x == 0 else math.sin(x) / x
        return density**2 / (1 + (f / fc) ** 2) * sinc * sinc

    total = 0.0
    # Piecewise over the sinc's lobes (zeros every 1/W), then the tail bounded analytically:
    # beyond F >> fc and 1/W the integrand averages n² fc² / f² · 1/(2 (π f W)²).
    top = max(200.0 / window_s, 200.0 * fc)
    edges = np.concatenate([[0.0], np.geomspace(min(fc, 1 / window_s) / 10, top, 400)])
    for a, b in zip(edges, edges[1:]):
        total += integrate.quad(integrand, a, b, limit=200)[0]
    total += density**2 * fc**2 / (2 * (math.pi * window_s) ** 2) / (3 * top**3)
    return math.sqrt(total)


def test_noise_formula_matches_the_frequency_domain_and_the_quoted_figures() -> None:
    gyro_fc = 1 / (2 * math.pi * 180e3 * 22e-9)  # 40.2 Hz
    acc_fc = 1 / (2 * math.pi * 110e3 * 10e-9)  # 144.7 Hz
    # Unaveraged: σ_x = n·sqrt(π fc / 2): the analog bandwidth, not the window, limits the noise.
    assert window_mean_noise_std(0.05, gyro_fc, 1e-12) == pytest.approx(0.05 * math.sqrt(math.pi * gyro_fc / 2))
    assert window_mean_noise_std(0.05, gyro_fc, 1e-12) == pytest.approx(0.40, abs=0.005)
    assert window_mean_noise_std(50e-6, acc_fc, 1e-12) == pytest.approx(0.75e-3, abs=0.01e-3)
    # A ~1 ms window averages a little: 0.38 °/s and 0.655 mg.
    for density, fc in ((0.05, gyro_fc), (50e-6, acc_fc)):
        for window in (1e-4, 1e-3, 0.998e-3, 1e-2, 0.1):
            assert window_mean_noise_std(density, fc, window) == pytest.approx(
                frequency_domain_sigma(density, fc, window), rel=2e-4)
    assert window_mean_noise_std(0.05, gyro_fc, 1e-3) == pytest.approx(0.380, abs=0.002)
    assert window_mean_noise_std(50e-6, acc_fc, 1e-3) == pytest.approx(0.655e-3, abs=0.003e-3)
    # W >> τ: plain averaging of white noise, n/sqrt(2W) (not the 1.1 °/s a 1 ms window would give unfiltered).
    assert window_mean_noise_std(0.05, gyro_fc, 10.0) == pytest.approx(0.05 / math.sqrt(20.0), rel=1e-3)


def _chi2_bounds(n: int, p: float = 1e-6) -> tuple[float, float]:
    lo, hi = stats.chi2.ppf([p / 2, 1 - p / 2], n - 1)
    return lo / (n - 1), hi / (n - 1)


def test_measured_noise_of_sets_100_ms_apart_has_the_derived_variance() -> None:
    fe = InertialFrontEnd(stationary(), np.random.default_rng(2024),
                          accelerometer=LIS3L02AS4.ideal(), gyro=ADXRS150.ideal())
    n = 20000
    window = MS  # 1 ms conversions, as the AD7739 at FW = 46 with CHOP does
    samples = np.empty((n, 4))
    for k in range(n):
        base = k * 100 * MS
        for ch in range(4):
            start = base + ch * MS
            samples[k, ch] = fe.mean_input_v(ch, start, start + window)
    noise = samples - np.array([0.0, 0.0, -V_PER_G, 0.0])
    lo, hi = _chi2_bounds(n)
    expected_v = [frequency_domain_sigma(50e-6, 144.686, 1e-3) * V_PER_G] * 3 + \
                 [frequency_domain_sigma(0.05, 40.19, 1e-3) * V_PER_DPS]
    for ch in range(4):
        ratio = np.var(noise[:, ch], ddof=1) / expected_v[ch] ** 2
        assert lo < ratio < hi, (ch, ratio)
        # Zero mean, and sets 100 ms apart uncorrelated (exp(-100 ms/τ) is below e^-25).
        assert abs(noise[:, ch].mean()) < 5 * expected_v[ch] / math.sqrt(n)
        r = np.corrcoef(noise[:-1, ch], noise[1:, ch])[0, 1]
        assert abs(r) < 5 / math.sqrt(n)
    # In units: about 0.38 °/s and 0.655 mg per 1 ms sample.
    assert volts_to_dps(float(np.std(noise[:, 3]))) == pytest.approx(0.380, rel=0.03)
    assert volts_to_g(float(np.std(noise[:, 0]))) == pytest.approx(0.655e-3, rel=0.03)
    # Channels are independent of each other.
    assert abs(np.corrcoef(noise[:, 0], noise[:, 3])[0, 1]) < 5 / math.sqrt(n)


def test_back_to_back_windows_are_correlated_as_the_filter_makes_them() -> None:
    fe = InertialFrontEnd(stationary(), np.random.default_rng(99), accelerometer=LIS3L02AS4.ideal(),
                          gyro=ADXRS150.ideal())
    n = 20000
    w = MS
    x = np.array([fe.mean_input_v(3, k * w, (k + 1) * w) for k in range(n)])
    tau = 180e3 * 22e-9
    u = 1e-3 / tau
    # Adjacent window means of an OU process: cov = σ²τ²(1-e^-u)²/W², var = σ²·2(u-1+e^-u)/u².
    rho = (1 - math.exp(-u)) ** 2 / (2 * (u - 1 + math.exp(-u)))  # 0.848 for the 40 Hz gyro
    r = np.corrcoef(x[:-1], x[1:])[0, 1]
    assert r == pytest.approx(rho, abs=0.02)
    ratio = np.var(x, ddof=1) / (window_mean_noise_std(0.05, 1 / (2 * math.pi * tau), 1e-3) * V_PER_DPS) ** 2
    # Correlated samples: the variance estimate is looser; ±10 % is > 5 σ for n_eff ≈ n(1-ρ)/(1+ρ).
    assert 0.9 < ratio < 1.1


def test_same_seed_same_samples_and_windows_must_advance() -> None:
    def run(seed: int) -> list[float]:
        fe = InertialFrontEnd(stadium(), np.random.default_rng(seed))
        return [fe.mean_input_v(ch, k * 100 * MS + ch * MS, k * 100 * MS + (ch + 1) * MS)
                for k in range(50) for ch in range(5)]

    assert run(5) == run(5)
    assert run(5) != run(6)
    fe = InertialFrontEnd(stationary(), np.random.default_rng(0))
    fe.mean_input_v(0, 10 * MS, 11 * MS)
    with pytest.raises(SamplingWindowError, match=r"^channel 0: sampling window starts at 10500000000 ps, before "
                                                  r"the previous window ended at 11000000000 ps"):
        fe.mean_input_v(0, 10 * MS + MS // 2, 12 * MS)
    with pytest.raises(SamplingWindowError, match=r"^channel 1: sampling window \[5, 5\) ps is empty"):
        fe.mean_input_v(1, 5, 5)
    with pytest.raises(SensorChannelError, match=r"^no analog channel 5: channels are 0\.\.4 \(ax, ay, az, yaw_rate, "
                                                 r"gyro_temp\)$"):
        fe.mean_input_v(5, 0, 1)
    with pytest.raises(HardwareTypeError, match=r"^channel must be an int, not True$"):
        fe.mean_input_v(True, 0, 1)  # type: ignore[arg-type]
    with pytest.raises(HardwareTypeError, match=r"^t_start_ps must be an int number of picoseconds, not 0\.5$"):
        fe.mean_input_v(0, 0.5, 1)  # type: ignore[arg-type]
    assert fe.mean_inputs_v([2, 3], [20 * MS, 21 * MS], [21 * MS, 22 * MS])[0] == pytest.approx(-V_PER_G, abs=0.01)


# --------------------------------------------------------------------------- errors at their size


def test_accelerometer_bias_scale_and_cross_axis() -> None:
    fe = front_end(acc_bias_g=(0.01, -0.02, 0.03), acc_scale_error=(0.0, 0.0, 0.05),
                   acc_cross_axis=((0.0, 0.0, 0.02), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    ax, ay, az = (volts_to_g(fe.noise_free_input_v(ch, 50.0)) for ch in range(3))
    assert ax == pytest.approx(0.01 + 0.02 * -1.0)  # bias plus 2 % of the -1 g on z
    assert ay == pytest.approx(-0.02)
    assert az == pytest.approx(-1.0 * 1.05 + 0.03)


def test_ratiometric_supply_and_divider_errors() -> None:
    fe = front_end(acc_vdd_v=3.0, acc_divider_error=0.01)
    # 3.0 V supply: 0.6 V/g, i.e. a -9.1 % scale error against the nominal 0.66 V/g...
    az = fe.noise_free_input_v(2, 1.0)
    ax = fe.noise_free_input_v(0, 1.0)
    # ...and a 1 % high divider lowers every axis by 1 % of Vdd/2 = 15 mV.
    assert ax == pytest.approx(-0.015)
    assert az == pytest.approx(-0.6 - 0.015)
    assert volts_to_g(az - ax, vdd_v=3.0) == pytest.approx(-1.0)


def test_gyro_bias_scale_and_g_sensitivity() -> None:
    traj = stadium(speeds_mps=(10.0,), hold_s=1000.0)
    fe = front_end(traj, gyr_bias_dps=0.5, gyr_scale_error=0.03, gyr_g_sensitivity_dps_per_g=(0.0, 0.1, 0.2))
    # At rest: bias plus 0.2 °/s/g times the -1 g on the down axis.
    assert volts_to_dps(fe.noise_free_input_v(3, 1.0)) == pytest.approx(0.5 - 0.2)
    t = 31.0  # 12 s of ramp over 60 m from t = 5 s, then 140 m more: on the southern bend
    state = traj.state_at(t - 180e3 * 22e-9)
    assert state.curvature_per_m != 0
    rate = math.degrees(10.0 / 36.5)
    expected = 1.03 * rate + 0.5 + 0.1 * state.lateral_accel_mps2 / G0 - 0.2
    assert volts_to_dps(fe.noise_free_input_v(3, t)) == pytest.approx(expected, rel=1e-12)



def test_the_gyro_saturates_at_its_range_and_its_null_is_an_offset() -> None:
    """On the stadium bend at 10 m/s the rate is v/r = 15.7 deg/s: a 10 deg/s part reads its
    range, with the sign of the turn; a null 40 mV above the reference adds 40 mV."""
    traj = stadium(speeds_mps=(10.0,), hold_s=1000.0)
    t = 31.0  # on the southern bend (see above)
    assert volts_to_dps(front_end(traj).noise_free_input_v(3, t)) == pytest.approx(math.degrees(10 / 36.5), rel=1e-12)
    assert front_end(traj, gyr_range_dps=10.0).noise_free_input_v(3, t) == pytest.approx(10.0 * V_PER_DPS, rel=1e-15)
    ccw = stadium(direction="ccw", speeds_mps=(10.0,), hold_s=1000.0)  # type: ignore[arg-type]
    assert front_end(ccw, gyr_range_dps=10.0).noise_free_input_v(3, t) == pytest.approx(-10.0 * V_PER_DPS, rel=1e-15)
    assert front_end(gyr_null_v=2.54).noise_free_input_v(3, 5.0) == pytest.approx(0.04, rel=1e-12)
    many = front_end(traj, gyr_range_dps=10.0, gyr_null_v=2.54).noise_free_input_v(3, np.array([5.0, t]))
    assert many.tolist() == pytest.approx([0.04, 10.0 * V_PER_DPS + 0.04], rel=1e-12)


def test_the_accelerometer_full_scale_sets_the_sensitivity_and_the_rails() -> None:
    """FS = 2 g: Vdd/5 per g, the output at a rail from (Vdd/2)/(Vdd/5) = 2.5 g; FS = 6 g:
    Vdd/15 per g, rails at 7.5 g. At 32 m/s on the 36.5 m bend the lateral force is
    v^2/r = 2.86 g: clipped at 2 g full scale, read whole at 6 g."""
    at_rest = front_end(acc_full_scale_g=6).noise_free_input_v(2, 5.0)
    assert at_rest == pytest.approx(-3.3 / 15, rel=1e-12)
    fast = stadium(speeds_mps=(32.0,), hold_s=1000.0)
    t = np.arange(20.0, 80.0, 0.05)
    states = fast.states(t - LIS3L02AS4().group_delay_s)
    t_bend = float(t[np.argmax(np.abs(states.lateral_accel_mps2))])
    lat_g = float(np.max(np.abs(states.lateral_accel_mps2))) / G0
    assert lat_g == pytest.approx(32.0**2 / 36.5 / G0, rel=1e-6)
    fs2 = front_end(fast).noise_free_input_v(1, t_bend)
    fs6 = front_end(fast, acc_full_scale_g=6).noise_free_input_v(1, t_bend)
    assert abs(fs2) == pytest.approx(3.3 / 2, rel=1e-15)  # the rail: Vdd/2 from zero g
    assert abs(fs6) / (3.3 / 15) == pytest.approx(lat_g, rel=1e-9)
    arr = front_end(fast).noise_free_input_v(1, np.array([t_bend]))
    assert float(arr[0]) == fs2
    with pytest.raises(SensorConfigError, match=r"^full_scale_g must be 2 or 6 \(the FS pin\), not 4$"):
        LIS3L02AS4(full_scale_g=4)

def test_turn_on_offsets_are_the_first_draws_of_the_stream() -> None:
    acc = dataclasses.replace(LIS3L02AS4.ideal(), noise_density_g_per_rthz=0.0, turn_on_sigma_g=2e-3)
    gyr = dataclasses.replace(ADXRS150.ideal(), noise_density_dps_per_rthz=0.0, turn_on_sigma_dps=0.3)
    fe = InertialFrontEnd(stationary(), np.random.default_rng(31), accelerometer=acc, gyro=gyr)
    z = np.random.default_rng(31).standard_normal(4)
    assert fe.gyro_turn_on_dps == pytest.approx(0.3 * z[3])
    assert volts_to_dps(fe.noise_free_input_v(3, 1.0)) == pytest.approx(0.3 * z[3])
    assert volts_to_g(fe.noise_free_input_v(0, 1.0)) == pytest.approx(2e-3 * z[0])
    # Over many power-ons the offsets have the configured spread.
    draws = [InertialFrontEnd(stationary(), np.random.default_rng(s), gyro=gyr).gyro_turn_on_dps for s in range(4000)]
    lo, hi = _chi2_bounds(4000)
    assert lo < np.var(draws, ddof=1) / 0.3**2 < hi


def test_temperature_coefficients() -> None:
    heat = BoardInstallation(temperature=TemperatureProfile([(0.0, 25.0), (100.0, 45.0)]))
    fe = front_end(installation=heat, acc_zero_g_tc_g_per_c=(0.5e-3, 0.0, 0.0),
                   acc_sensitivity_tc_per_c=(0.0, 0.0, 1e-4), gyr_null_tc_dps_per_c=0.06)
    assert volts_to_g(fe.noise_free_input_v(0, 0.0)) == pytest.approx(0.0, abs=1e-15)
    # At 45 °C (20 °C above the reference): 10 mg of zero-g drift, 0.2 % more sensitivity, 1.2 °/s of null.
    assert volts_to_g(fe.noise_free_input_v(0, 200.0)) == pytest.approx(10e-3)
    assert volts_to_g(fe.noise_free_input_v(2, 200.0)) == pytest.approx(-1.002)
    assert volts_to_dps(fe.noise_free_input_v(3, 200.0)) == pytest.approx(1.2)
    assert volts_to_celsius(fe.noise_free_input_v(4, 200.0)) == pytest.approx(45.0)
    assert fe.true_value(4, 50.0) == pytest.approx(35.0)


@pytest.mark.parametrize("power_on_s", [0.0, -120.0, 30.0])
def test_warm_up_drift_follows_c2_plus_c1_one_minus_exp(power_on_s: float) -> None:
    fe = front_end(power_on_s=power_on_s, acc_warmup_c1_g=(0.0, 0.0, 1e-3), acc_warmup_tau_s=300.0,
                   acc_bias_g=(0.0, 0.0, 0.004), gyr_warmup_c1_dps=0.25, gyr_warmup_tau_s=800.0, gyr_bias_dps=-0.1)
    rc_acc, rc_gyr = 110e3 * 10e-9, 180e3 * 22e-9
    for t in (0.0, 10.0, 100.0, 300.0, 900.0, 5000.0):
        on_acc = max(t - rc_acc - power_on_s, 0.0)
        on_gyr = max(t - rc_gyr - power_on_s, 0.0)
        assert volts_to_g(fe.noise_free_input_v(2, t)) == pytest.approx(
            -1.0 + 0.004 + 1e-3 * (1 - math.exp(-on_acc / 300.0)), rel=1e-12)
        assert volts_to_dps(fe.noise_free_input_v(3, t)) == pytest.approx(
            -0.1 + 0.25 * (1 - math.exp(-on_gyr / 800.0)), rel=1e-12, abs=1e-15)


def test_misalignment_and_mounting() -> None:
    traj = trajectory_from_segments([SpeedChange(20.0, 2.0, 1.0), Straight(1000.0)])
    t = 4.0  # constant 2 m/s² forward
    yaw = 0.01
    fe = front_end(traj, installation=BoardInstallation(yaw_misalignment_rad=yaw))
    assert volts_to_g(fe.noise_free_input_v(0, t)) == pytest.approx(2.0 * math.cos(yaw) / G0)
    assert volts_to_g(fe.noise_free_input_v(1, t)) == pytest.approx(-2.0 * math.sin(yaw) / G0)
    # Sensor X along the board's -y, Y along +x; gyro sensing axis up: every sign flips accordingly.
    fe2 = front_end(traj, acc_mounting=("-y", "+x", "+z"), gyr_mounting="-z")
    assert volts_to_g(fe2.noise_free_input_v(1, t)) == pytest.approx(2.0 / G0)
    assert volts_to_g(fe2.noise_free_input_v(0, t)) == pytest.approx(0.0, abs=1e-15)
    turning = front_end(stadium(speeds_mps=(10.0,), hold_s=1000.0), gyr_mounting="-z")
    assert volts_to_dps(turning.noise_free_input_v(3, 31.0)) == pytest.approx(-math.degrees(10 / 36.5))


@settings(max_examples=30)
@given(st.lists(st.floats(0.0, 500.0), min_size=1, max_size=8), st.integers(0, 4))
def test_scalar_and_array_noise_free_inputs_agree(times: list[float], channel: int) -> None:
    heat = BoardInstallation(yaw_misalignment_rad=0.01, temperature=TemperatureProfile([(0.0, 20.0), (400.0, 40.0)]))
    fe = InertialFrontEnd(stadium(), np.random.default_rng(3), installation=heat, power_on_s=-10.0)
    many = fe.noise_free_input_v(channel, np.array(times))
    for i, t in enumerate(times):
        assert fe.noise_free_input_v(channel, t) == pytest.approx(float(many[i]), rel=1e-12, abs=1e-15)


# --------------------------------------------------------------------------- parameter errors


@pytest.mark.parametrize(
    "make, error, message",
    [
        (lambda: LIS3L02AS4(vdd_v=5.0), SensorConfigError, r"^vdd_v must be <= 3\.6, not 5\.0$"),
        (lambda: LIS3L02AS4(bias_g=(0.0, 0.0)), HardwareTypeError,  # type: ignore[arg-type]
         r"^bias_g must be a sequence of 3 numbers"),
        (lambda: LIS3L02AS4(cross_axis=((0.1, 0, 0), (0, 0, 0), (0, 0, 0))), SensorConfigError,
         r"^cross_axis\[0\]\[0\] must be 0 \(the diagonal is scale_error\), not 0\.1$"),
        (lambda: LIS3L02AS4(mounting=("+x", "+x", "+z")), SensorConfigError,
         r"^mounting must use each board axis once, not \('\+x', '\+x', '\+z'\)$"),
        (lambda: LIS3L02AS4(mounting=("+x", "+w", "+z")), SensorConfigError,
         r"^mounting\[1\] must be one of \+x, -x, \+y, -y, \+z, -z, not '\+w'$"),
        (lambda: LIS3L02AS4(load_c_f=-1e-9), SensorConfigError, r"^load_c_f must be > 0\.0, not -1e-09$"),
        (lambda: ADXRS150(noise_density_dps_per_rthz=-0.05), SensorConfigError,
         r"^noise_density_dps_per_rthz must be >= 0\.0, not -0\.05$"),
        (lambda: ADXRS150(warmup_tau_s="300"), HardwareTypeError,  # type: ignore[arg-type]
         r"^warmup_tau_s must be a real number, not '300'"),
        (lambda: InertialFrontEnd(stationary(), np.random.default_rng(0), gravity_mps2=98.1), SensorConfigError,
         r"^gravity_mps2 must be <= 9\.9, not 98\.1$"),
        (lambda: InertialFrontEnd(stationary(), 5), HardwareTypeError,  # type: ignore[arg-type]
         r"^rng must be a numpy\.random\.Generator, not 5$"),
    ],
)
def test_parameter_errors_name_the_value(make: object, error: type[HardwareError], message: str) -> None:
    with pytest.raises(error, match=message) as info:
        make()  # type: ignore[operator]
    assert isinstance(info.value, HardwareError)


def test_default_parts_carry_the_hardware_md_figures() -> None:
    acc, gyr = LIS3L02AS4(), ADXRS150()
    assert acc.sensitivity_v_per_g == pytest.approx(0.66)
    assert acc.bandwidth_hz == pytest.approx(144.7, abs=0.1)
    assert gyr.bandwidth_hz == pytest.approx(40.2, abs=0.1)
    assert gyr.temperature_output_v(25.0) == pytest.approx(2.50)
    assert gyr.temperature_output_v(35.0) == pytest.approx(2.584)
    # A default board at rest: gyro reads its -0.2 °/s g-sensitivity plus the turn-on draw.
    fe = InertialFrontEnd(stationary(), np.random.default_rng(1), accelerometer=LIS3L02AS4(),
                          gyro=dataclasses.replace(ADXRS150(), turn_on_sigma_dps=0.0))
    assert volts_to_dps(fe.noise_free_input_v(3, 0.0)) == pytest.approx(-0.2)
    # Warm-up: after 5 T the accelerometer has drifted by (1 - e^-5) of its 1 mg.
    assert volts_to_g(fe.noise_free_input_v(2, 1500.0)) - volts_to_g(fe.noise_free_input_v(2, 0.0)) == \
        pytest.approx(1e-3 * ((1 - math.exp(-(1500.0 - 1.1e-3) / 300.0)) - 0.0), rel=1e-6)

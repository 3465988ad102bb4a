"""Both boards in the loop: the host stream, the own sync mode under PPS loss, the ADC figures."""

from __future__ import annotations

import math

import pytest

from emulator.bench import Bench
from emulator.run import run_scenario
from emulator.scenario import load_scenario
from emulator.sim.time import PS_PER_S, PS_PER_US
from protocol import host as hp
from protocol.host import encode_command


ERRORS_OFF = [
    "sensors.accelerometer.bias_mg=[0,0,0]", "sensors.accelerometer.scale_error_ppm=[0,0,0]",
    "sensors.accelerometer.cross_axis_pct=0", "sensors.accelerometer.warmup_c1_mg=0",
    "sensors.accelerometer.warmup_c2_mg=0", "sensors.accelerometer.tempco_bias_mg_per_c=[0,0,0]",
    "sensors.accelerometer.tempco_scale_ppm_per_c=0",
    "sensors.gyro.bias_dps=0", "sensors.gyro.scale_error_ppm=0", "sensors.gyro.warmup_c1_dps=0",
    "sensors.gyro.warmup_c2_dps=0", "sensors.gyro.turn_on_sigma_dps=0", "sensors.gyro.g_sensitivity_dps_per_g=0",
    "sensors.gyro.tempco_dps_per_c=0",
]


def build(overrides: list[str], name: str = "stadium_paper") -> Bench:
    return Bench(load_scenario(name, overrides))


def test_host_stream_carries_every_set_and_fix_and_answers_status():
    bench = build(["run.duration_s=20"])
    decoder = hp.HostFrameDecoder()
    messages: list = []
    bench.host_wire.listeners.append(lambda fr: messages.extend(decoder.feed(bytes([fr.byte]))))
    assigned = {}
    bench.nav.on_set.append(lambda rec: assigned.__setitem__(rec.frame.sequence, rec.assigned_ps))
    bench.start()
    bench.kernel.schedule(5 * PS_PER_S, bench.host_pc_tx.write_bytes, encode_command("status"))
    bench.kernel.schedule(6 * PS_PER_S, bench.host_pc_tx.write_bytes, b"frobnicate\n")
    bench.run()
    sets = [m for m in messages if isinstance(m, hp.InertialSet)]
    fixes = [m for m in messages if isinstance(m, hp.GpsFix)]
    sols = [m for m in messages if isinstance(m, hp.NavSolution)]
    replies = [m for m in messages if isinstance(m, hp.CommandReply)]
    status = [m for m in messages if isinstance(m, hp.Status)]
    assert len(sets) == bench.nav.counters.sets_received == 200
    # the assigned times on the stream are exactly those the sync metric uses
    assert all(m.assigned_time_ps == assigned[m.sequence] for m in sets)
    assert len(fixes) == bench.nav.counters.fixes == 20
    assert all(f.matched_pps for f in fixes)
    assert sols, "the solution is sent once the filter has initialised"
    assert decoder.frames_crc_failed == 0
    assert [r.result for r in replies] == [hp.ResultCode.OK, hp.ResultCode.UNKNOWN_COMMAND]
    assert len(status) == 1 and status[0].reply_to == replies[0].command_id
    assert status[0].sets_received >= 50  # answered around t = 5 s


def test_host_sync_command_switches_mode():
    bench = build(["run.duration_s=6", "ekf.enabled=false"])
    bench.start()
    bench.kernel.schedule(2 * PS_PER_S + 500 * 10**9, bench.host_pc_tx.write_bytes, encode_command("sync", "single"))
    bench.run()
    assert bench.nav.mode == "single"
    # no start after the switch but the one that anchors single mode
    assert bench.nav.counters.starts_sent == 4


def _max_err_between(joined, t0, t1):
    return max((abs(e[0]) for t, a, e in joined if t0 <= t.centroids_ps[0] / PS_PER_S < t1), default=0.0)


def _run_pps_loss(mode: str):
    bench = Bench(load_scenario("sync_drift", [
        f"sync.mode={mode}", "run.duration_s=280", "ekf.enabled=false", "host.enabled=false",
        "gps.outages=[[200.0, 260.0]]", "gps.pps_during_outage=false"]))
    joined = []
    bench.sync.listeners.append(lambda t, a, e: joined.append((t, a, e)))
    bench.start()
    bench.run()
    return bench, joined


@pytest.fixture(scope="module")
def pps_loss_runs():
    return {mode: _run_pps_loss(mode) for mode in ("per-pps", "pps-timestamp")}


def test_own_mode_survives_pps_loss(pps_loss_runs):
    per_pps = _max_err_between(pps_loss_runs["per-pps"][1], 200, 261)
    own = _max_err_between(pps_loss_runs["pps-timestamp"][1], 200, 261)
    # per-PPS free-runs: up to eps_i x 61 s = 3 ms; the own mode keeps time on the nav timer
    assert per_pps > 1000
    assert own <= 0.5 * per_pps
    assert own <= 100  # rate-compensated: well under 0.1 ms


def test_per_pps_free_runs_within_its_bound_and_resumes(pps_loss_runs):
    bench, joined = pps_loss_runs["per-pps"]
    assert bench.inertial.free_run_entries == 1
    eps_i = 50e-6
    bound_us = eps_i * (60 + 1) * 1e6 + 30 + 2  # eps_i x (gap + 1 s) + latency spread + quantum
    assert _max_err_between(joined, 200, 261) <= bound_us
    # after PPS returns the per-PPS error is back to its usual size
    assert _max_err_between(joined, 262, 280) < 75
    assert bench.nav.counters.sets_lost == 0


def test_own_mode_on_a_clean_run_is_no_worse_than_per_pps_plus_20_us(pps_loss_runs):
    per_pps = _max_err_between(pps_loss_runs["per-pps"][1], 2, 199)
    own = _max_err_between(pps_loss_runs["pps-timestamp"][1], 2, 199)
    assert own <= per_pps + 20


@pytest.mark.parametrize("fw,chop,expected_us", [(46, "true", 4 * (128 * 46 + 249) / 6.144), (93, "false", 4 * (64 * 93 + 206) / 6.144)])
def test_fw_and_chop_change_the_measured_conversion_times(fw, chop, expected_us):
    r = run_scenario("stadium_paper", ["run.duration_s=2", f"adc.fw={fw}", f"adc.chop={chop}", "ekf.enabled=false"])
    adc = r.summary["adc"]
    assert adc["set_conversion_time_us"] == pytest.approx(expected_us, abs=1.0)  # 3995.4 / 4009.1 us
    assert all(t == pytest.approx(expected_us / 4, abs=0.25) for t in adc["conversion_time_us"])


def test_a_level_board_at_rest_reads_one_g_down_through_the_adc():
    """Codes decoded back to units agree with the truth within noise + 1 LSB (errors off)."""
    bench = build(["run.duration_s=3", "ekf.enabled=false", "vehicle.start_delay_s=100", *ERRORS_OFF])
    codes = []
    bench.nav.on_set.append(lambda rec: codes.append(rec.frame.codes))
    bench.start()
    bench.run()
    lsb_v = 1.25 / 2**23

    def g(code):
        return (code - 2**23) * lsb_v / 0.66

    az = [g(c[2]) for c in codes]
    ax = [g(c[0]) for c in codes]
    rate = [(c[3] - 2**23) * (2.5 / 2**23) / 0.0125 for c in codes]
    n = len(codes)
    assert n == 30
    mean_az = sum(az) / n
    # noise per sample from the noise density through the analog bandwidth: 50 ug/rtHz x
    # sqrt(pi/2 x 50 Hz) ~ 0.44 mg (accelerometer), 0.05 deg/s/rtHz x sqrt(pi/2 x 40 Hz) ~ 0.40 deg/s
    sigma_g = 50e-6 * math.sqrt(math.pi / 2 * 50.0)
    sigma_dps = 0.05 * math.sqrt(math.pi / 2 * 40.0)
    assert mean_az == pytest.approx(-1.0, abs=4 * sigma_g / math.sqrt(n) + lsb_v / 0.66)
    assert abs(sum(ax) / n) < 4 * sigma_g / math.sqrt(n) + 1e-6
    assert abs(sum(rate) / n) < 4 * sigma_dps / math.sqrt(n) + 1e-4
    sd_ax = math.sqrt(sum((x - sum(ax) / n) ** 2 for x in ax) / (n - 1))
    assert 0.5 * sigma_g < sd_ax < 1.6 * sigma_g


def test_on_the_arc_yaw_rate_and_lateral_acceleration_are_v2_over_r():
    """Clockwise stadium: turning right, yaw rate +v/R (clockwise positive), lateral +v^2/R."""
    bench = build(["run.duration_s=60", "ekf.enabled=false", "vehicle.direction=clockwise", *ERRORS_OFF])
    rows = []
    bench.nav.on_set.append(lambda rec: rows.append((rec.assigned_ps[0] / PS_PER_S, rec.frame.codes)))
    bench.start()
    bench.run()
    checked = 0
    for t, codes in rows:
        st = bench.trajectory.state_at(t)
        if abs(st.curvature_per_m) < 1e-6 or st.speed_mps < 3 or abs(st.accel_mps2) > 0.01:
            continue
        v, r = st.speed_mps, 1 / abs(st.curvature_per_m)
        rate_dps = (codes[3] - 2**23) * (2.5 / 2**23) / 0.0125
        ay_g = (codes[1] - 2**23) * (1.25 / 2**23) / 0.66
        assert rate_dps == pytest.approx(math.degrees(v / r), abs=4 * 0.40)  # 4 sigma of the sampled noise
        assert ay_g * 9.80665 == pytest.approx(v * v / r, abs=4 * 0.75e-3 * 9.80665)
        checked += 1
    assert checked > 20

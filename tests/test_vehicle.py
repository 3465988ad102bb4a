"""Vehicle truth: stadium geometry, speed profiles, segment scripts, forces, geodesy.

Expected values come from first principles in each test (circle geometry, finite
differences of the position, the WGS-84 ellipsoid in ECEF), not from the module's formulas.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from emulator.hw.errors import GeodeticError, HardwareError, HardwareTypeError, TrajectoryError
from emulator.hw.vehicle import (
    SOFIA,
    STANDARD_GRAVITY_MPS2,
    Arc,
    BoardInstallation,
    GeodeticOrigin,
    SpeedChange,
    Stop,
    Straight,
    Trajectory,
    angular_rate_body,
    geodetic_to_ned,
    jerk_limited_transition,
    ned_to_geodetic,
    specific_force_body,
    stadium,
    stationary,
    trajectory_from_segments,
)

STRAIGHT_M = 84.39
RADIUS_M = 36.5
LAP_M = 2 * STRAIGHT_M + 2 * math.pi * RADIUS_M  # 398.116 m, the 400 m athletics track


def wrap_pi(x: np.ndarray) -> np.ndarray:
    return (x + np.pi) % (2 * np.pi) - np.pi


# --------------------------------------------------------------------------- stadium geometry


@pytest.mark.parametrize("direction, course0", [("cw", math.pi / 2), ("ccw", 3 * math.pi / 2)])
def test_stadium_starts_at_rest_at_the_midpoint_of_the_northern_bend(direction: str, course0: float) -> None:
    traj = stadium(direction=direction)  # type: ignore[arg-type]
    s0 = traj.state_at(0.0)
    # P0: the northern bend's centre is STRAIGHT/2 north of the track centre, P0 one radius beyond it.
    assert s0.north_m == pytest.approx(STRAIGHT_M / 2 + RADIUS_M, abs=1e-12)
    assert s0.east_m == pytest.approx(0.0, abs=1e-12)
    assert s0.course_rad == pytest.approx(course0, abs=1e-12)
    assert s0.speed_mps == 0.0
    # Standing until the start delay, moving after it.
    assert traj.state_at(4.999).speed_mps == 0.0
    assert traj.state_at(4.999).distance_m == 0.0
    assert traj.state_at(5.5).speed_mps > 0.0


def test_stadium_lap_length_and_closure() -> None:
    traj = stadium()
    assert traj.path.length_m == pytest.approx(LAP_M, rel=1e-14)
    start = traj.path.pose_at(0.0)
    # Just before the lap ends, the element integration must have come back to P0.
    end = traj.path.pose_at(LAP_M * (1 - 1e-15))
    assert end[0] == pytest.approx(start[0], abs=1e-9)
    assert end[1] == pytest.approx(start[1], abs=1e-9)
    assert (end[2] - start[2]) == pytest.approx(2 * math.pi, abs=1e-9)  # one full clockwise turn


def test_stadium_points_lie_on_the_track() -> None:
    traj = stadium()
    s = np.linspace(0.0, 3 * LAP_M, 20001)
    n, e, _, kappa, _ = traj.path.poses(s)
    half = STRAIGHT_M / 2
    on_north_bend = n > half + 1e-9
    on_south_bend = n < -half - 1e-9
    on_straight = ~(on_north_bend | on_south_bend)
    # Bends: at distance R from their centres; straights: at |east| = R.
    np.testing.assert_allclose(np.hypot(n[on_north_bend] - half, e[on_north_bend]), RADIUS_M, atol=1e-9)
    np.testing.assert_allclose(np.hypot(n[on_south_bend] + half, e[on_south_bend]), RADIUS_M, atol=1e-9)
    np.testing.assert_allclose(np.abs(e[on_straight]), RADIUS_M, atol=1e-9)
    # Clockwise: every bend turns right.
    assert np.all(kappa[on_north_bend | on_south_bend] == pytest.approx(1 / RADIUS_M))
    assert np.all(kappa[on_straight & (np.abs(n) < half - 1e-6)] == 0.0)


def test_course_is_continuous_and_matches_the_motion() -> None:
    traj = stadium()
    dt = 1e-3
    t = np.arange(0.0, 200.0, dt)
    s = traj.states(t)
    dcourse = wrap_pi(np.diff(s.course_rad))
    # Largest yaw rate: 10 m/s on R = 36.5 m, 0.274 rad/s.
    assert np.max(np.abs(dcourse)) <= 10 / RADIUS_M * dt * 1.0001
    # Yaw rate = d(course)/dt, speed = |d(position)/dt|, direction of motion = course.
    same_element = np.diff(s.curvature_per_m) == 0  # the yaw rate steps where a bend begins
    assert same_element.sum() > 0.999 * same_element.size
    np.testing.assert_allclose((dcourse / dt)[same_element],
                               0.5 * (s.yaw_rate_radps[:-1] + s.yaw_rate_radps[1:])[same_element], atol=1e-6)
    vn = np.diff(s.north_m) / dt
    ve = np.diff(s.east_m) / dt
    v_mid = 0.5 * (s.speed_mps[:-1] + s.speed_mps[1:])
    np.testing.assert_allclose(np.hypot(vn, ve), v_mid, atol=1e-4)
    moving = (v_mid > 0.5) & same_element
    heading = np.arctan2(ve, vn)
    course_mid = s.course_rad[:-1] + 0.5 * dcourse
    assert np.max(np.abs(wrap_pi(heading[moving] - course_mid[moving]))) < 1e-6
    # Along-track acceleration = dv/dt.
    np.testing.assert_allclose(np.diff(s.speed_mps) / dt, 0.5 * (s.accel_mps2[:-1] + s.accel_mps2[1:]), atol=1e-6)


def test_lateral_acceleration_is_the_normal_part_of_the_acceleration_vector() -> None:
    traj = stadium()
    dt = 1e-3
    t = np.arange(10.0, 120.0, dt)
    s = traj.states(t)
    vn = s.speed_mps * np.cos(s.course_rad)
    ve = s.speed_mps * np.sin(s.course_rad)
    an = np.gradient(vn, dt)
    ae = np.gradient(ve, dt)
    # Right of the direction of travel (course + 90 degrees clockwise) is (-sin, cos) in (N, E).
    a_right = -an * np.sin(s.course_rad) + ae * np.cos(s.course_rad)
    a_fwd = an * np.cos(s.course_rad) + ae * np.sin(s.course_rad)
    inner = slice(2, -2)
    # Away from the bend entries (where the curvature steps, so the finite difference smears).
    smooth = np.abs(np.gradient(s.curvature_per_m))[inner] == 0
    np.testing.assert_allclose(a_right[inner][smooth], s.lateral_accel_mps2[inner][smooth], atol=2e-3)
    np.testing.assert_allclose(a_fwd[inner][smooth], s.accel_mps2[inner][smooth], atol=2e-3)


@pytest.mark.parametrize("direction, sign", [("cw", 1.0), ("ccw", -1.0)])
def test_on_the_bend_yaw_rate_is_v_over_r_and_lateral_accel_v2_over_r(direction: str, sign: float) -> None:
    traj = stadium(direction=direction, speeds_mps=(10.0,), hold_s=1000.0)  # type: ignore[arg-type]
    t = np.arange(40.0, 200.0, 0.05)
    s = traj.states(t)
    assert np.all(s.speed_mps == pytest.approx(10.0))  # constant after the start-up ramp
    on_bend = s.curvature_per_m != 0
    assert on_bend.sum() > 1000
    np.testing.assert_allclose(s.yaw_rate_radps[on_bend], sign * 10.0 / RADIUS_M, rtol=1e-12)
    np.testing.assert_allclose(s.lateral_accel_mps2[on_bend], sign * 100.0 / RADIUS_M, rtol=1e-12)
    np.testing.assert_allclose(s.yaw_rate_radps[~on_bend], 0.0)
    # A lap at 10 m/s takes LAP_M / 10 s: the position repeats.
    later = traj.states(t + LAP_M / 10.0)
    np.testing.assert_allclose(later.north_m, s.north_m, atol=1e-6)
    np.testing.assert_allclose(later.east_m, s.east_m, atol=1e-6)


def test_stadium_speed_alternates_between_its_speeds() -> None:
    traj = stadium(speeds_mps=(5.0, 10.0), hold_s=20.0, start_delay_s=5.0, max_accel_mps2=1.0, max_jerk_mps3=0.5)
    # 0 -> 5 m/s: dv = 5 >= a^2/j = 2, a trapezoid of a/j + dv/a = 2 + 5 = 7 s; the 5 <-> 10 changes too.
    ramp = 7.0
    assert traj.state_at(5.0 + ramp + 10.0).speed_mps == pytest.approx(5.0)
    assert traj.state_at(5.0 + ramp + 20.0 + ramp + 10.0).speed_mps == pytest.approx(10.0)
    period = 2 * (20.0 + ramp)
    assert traj.speed.period_s == pytest.approx(period)
    t = np.linspace(12.0, 12.0 + period, 997)
    a = traj.states(t)
    b = traj.states(t + 5 * period)
    np.testing.assert_allclose(b.speed_mps, a.speed_mps, atol=1e-9)
    # Each period covers hold·(5 + 10) + two ramps at the mean speed 7.5 m/s.
    np.testing.assert_allclose(b.distance_m - a.distance_m, 5 * (20.0 * 15.0 + 2 * ramp * 7.5), rtol=1e-12)
    assert a.speed_mps.min() == pytest.approx(5.0) and a.speed_mps.max() == pytest.approx(10.0)


@settings(max_examples=60)
@given(st.lists(st.floats(0.0, 3000.0), min_size=1, max_size=20))
def test_scalar_and_vector_queries_agree(times: list[float]) -> None:
    traj = _city()
    many = traj.states(np.array(times))
    for i, t in enumerate(times):
        one = traj.state_at(t)
        for name in ("north_m", "east_m", "distance_m", "speed_mps", "accel_mps2", "lateral_accel_mps2",
                     "yaw_rate_radps", "curvature_per_m", "grade_rad"):
            assert getattr(one, name) == pytest.approx(float(getattr(many, name)[i]), rel=1e-12, abs=1e-9), name
        assert abs(wrap_pi(np.array(one.course_rad - many.course_rad[i]))) < 1e-12


def test_times_before_zero_are_the_start() -> None:
    traj = stadium()
    assert traj.state_at(-1.0).north_m == traj.state_at(0.0).north_m
    assert traj.states(np.array([-5.0, 0.0])).speed_mps.tolist() == [0.0, 0.0]


# --------------------------------------------------------------------------- jerk-limited speed


@settings(max_examples=200)
@given(st.floats(0.0, 30.0), st.floats(0.0, 30.0), st.floats(0.1, 5.0), st.floats(0.1, 5.0))
def test_jerk_limited_transition_reaches_target_within_limits(v0: float, v1: float, a_max: float, j_max: float) -> None:
    pieces = jerk_limited_transition(v0, v1, a_max, j_max)
    v, a, s, t = v0, 0.0, 0.0, 0.0
    peak = 0.0
    for duration, jerk in pieces:
        assert abs(jerk) == pytest.approx(j_max)  or jerk == 0.0
        assert duration > 0
        s += v * duration + a * duration**2 / 2 + jerk * duration**3 / 6
        v += a * duration + jerk * duration**2 / 2
        a += jerk * duration
        t += duration
        peak = max(peak, abs(a - jerk * duration), abs(a))
    assert v == pytest.approx(v1, abs=1e-9)
    assert a == pytest.approx(0.0, abs=1e-9)
    assert peak <= a_max * (1 + 1e-9)
    dv = abs(v1 - v0)
    # Minimum-time profile: a trapezoid when a_max is reachable, a triangle otherwise.
    expected_t = dv / a_max + a_max / j_max if dv >= a_max**2 / j_max else 2 * math.sqrt(dv / j_max)
    assert t == pytest.approx(expected_t if dv else 0.0, rel=1e-9)
    assert s == pytest.approx((v0 + v1) / 2 * t, rel=1e-9, abs=1e-9)


def test_speed_change_on_the_trajectory_is_smooth_and_bounded() -> None:
    traj = trajectory_from_segments([SpeedChange(12.0, 1.2, 0.6), Straight(1000.0)])
    t = np.arange(0.0, 40.0, 1e-3)
    s = traj.states(t)
    assert s.speed_mps[-1] == pytest.approx(12.0)
    assert np.max(np.abs(s.accel_mps2)) <= 1.2 + 1e-12
    jerk = np.diff(s.accel_mps2) / 1e-3
    assert np.max(np.abs(jerk)) <= 0.6 * (1 + 1e-6)
    # No step in acceleration anywhere: jerk-limited.
    assert np.max(np.abs(np.diff(s.accel_mps2))) < 1e-3


# --------------------------------------------------------------------------- segment scripts


def _city() -> Trajectory:
    return trajectory_from_segments(
        [Stop(5.0), SpeedChange(10.0), Straight(200.0), Stop(10.0), SpeedChange(5.0),
         Arc(20.0, math.pi / 2, "right"), Straight(100.0, grade_rad=0.05), Arc(30.0, math.pi, "left"),
         Straight(50.0)],
        start_north_m=10.0, start_east_m=-20.0, start_course_rad=0.0,
    )


def test_city_script_stops_exactly_at_the_stop_point() -> None:
    traj = _city()
    t = np.arange(0.0, 200.0, 0.01)
    s = traj.states(t)
    stopped = (s.speed_mps == 0.0) & (t > 6.0)
    assert stopped.any()
    # It stands exactly 200 m north of the start, for 10 s.
    np.testing.assert_allclose(s.north_m[stopped], 210.0, atol=1e-6)
    np.testing.assert_allclose(s.east_m[stopped], -20.0, atol=1e-9)
    duration = t[stopped][-1] - t[stopped][0]
    assert duration == pytest.approx(10.0, abs=0.02)
    assert np.max(s.speed_mps) == pytest.approx(10.0)
    assert np.min(s.accel_mps2) >= -1.5 - 1e-12  # the Stop's default deceleration limit


def test_city_script_geometry_and_continuation() -> None:
    traj = _city()
    # After the right quarter turn of R = 20 at (210, -20) heading north: centre (210, 0), exit (230, 0) heading east.
    path = traj.path
    n, e, chi, _, _ = path.pose_at(200.0 + 20.0 * math.pi / 2)
    assert (n, e) == pytest.approx((230.0, 0.0), abs=1e-9)
    assert chi == pytest.approx(math.pi / 2)
    assert path.pose_at(250.0 + 20.0 * math.pi / 2)[4] == 0.05  # the graded straight
    # Then 100 m east, a left half turn of R = 30 (to (290, 100) heading west), 50 m west, then straight on.
    total = 200.0 + 10 * math.pi + 100.0 + 30 * math.pi + 50.0
    assert path.length_m == pytest.approx(total)
    n, e, chi, _, _ = path.pose_at(total + 1000.0)
    assert (n, e) == pytest.approx((290.0, 100.0 - 50.0 - 1000.0), abs=1e-6)
    assert chi % (2 * math.pi) == pytest.approx(3 * math.pi / 2)
    late = traj.state_at(10_000.0)
    assert late.speed_mps == pytest.approx(5.0)
    assert late.course_rad == pytest.approx(3 * math.pi / 2)


def test_overlapping_speed_changes_are_refused_with_the_distances() -> None:
    # 0 -> 10 m/s at 1 m/s², 0.5 m/s³ takes 12 s and 60 m: a change at 20 m comes too early.
    with pytest.raises(TrajectoryError, match=r"^segment 2: the previous speed change ends at 60\.0\d* m, "
                                              r"after this one's start at 20\.0 m"):
        trajectory_from_segments([SpeedChange(10.0), Straight(20.0), SpeedChange(5.0), Straight(100.0)])


def test_stop_without_room_to_brake_is_refused() -> None:
    # The climb to 10 m/s ends at 60 m; braking from it at 1.5 m/s², 1 m/s³ takes
    # 10/1.5 + 1.5 s at a mean 5 m/s = 40.8 m, but the stop point is 1 m further on.
    with pytest.raises(TrajectoryError, match=r"^segment 3 \(Stop\): braking from 10\.0 m/s needs 40\.83\d* m "
                                              r"but only 1\.0\d* m are left"):
        trajectory_from_segments([SpeedChange(10.0), Straight(60.0), Straight(1.0), Stop(1.0)])


def test_standing_vehicle_with_path_left_is_refused() -> None:
    with pytest.raises(TrajectoryError, match=r"at rest at 0\.0 m with path to drive up to 10\.0 m"):
        trajectory_from_segments([Straight(10.0), SpeedChange(3.0), Straight(10.0)])
    with pytest.raises(TrajectoryError, match=r"^the vehicle ends at rest at 0\.0 m but the path goes on to 10\.0 m"):
        trajectory_from_segments([Stop(3.0), Straight(10.0)])


@pytest.mark.parametrize(
    "segments, error, message",
    [
        ([Straight(-1.0)], TrajectoryError, r"^length_m of segment 0 must be > 0\.0, not -1\.0$"),
        ([Straight("10")], HardwareTypeError, r"^length_m of segment 0 must be a real number, not '10' \(str\)$"),  # type: ignore[arg-type]
        ([Straight(1.0), Arc(5.0, 1.0, "up")], TrajectoryError,  # type: ignore[arg-type]
         r"^direction of segment 1 must be 'left' or 'right', not 'up'$"),
        ([Straight(1.0, grade_rad=5.0)], TrajectoryError, r"^grade_rad of segment 0 must be <= 0\.5, not 5\.0$"),
        ([SpeedChange(-1.0), Straight(1.0)], TrajectoryError, r"^target_mps of segment 0 must be >= 0\.0, not -1\.0$"),
        ([Stop(1.0)], TrajectoryError, r"^a segment list needs at least one Straight or Arc$"),
        ([Straight(1.0), "left"], HardwareTypeError, r"^segment 1 must be a Straight, Arc, SpeedChange or Stop, not 'left'$"),  # type: ignore[list-item]
    ],
)
def test_segment_errors_name_the_value(segments: list[object], error: type[HardwareError], message: str) -> None:
    with pytest.raises(error, match=message) as info:
        trajectory_from_segments(segments)  # type: ignore[arg-type]
    assert isinstance(info.value, HardwareError)
    assert isinstance(info.value, TypeError if error is HardwareTypeError else ValueError)


def test_stadium_parameter_errors() -> None:
    with pytest.raises(TrajectoryError, match=r"^direction must be 'cw' or 'ccw', not 'left'$"):
        stadium(direction="left")  # type: ignore[arg-type]
    with pytest.raises(TrajectoryError, match=r"^speeds_mps\[1\] must be > 0\.0, not -3\.0$"):
        stadium(speeds_mps=(5.0, -3.0))
    with pytest.raises(TrajectoryError, match=r"^radius_m must be > 0\.0, not 0\.0$"):
        stadium(radius_m=0.0)


# --------------------------------------------------------------------------- forces and rates


def test_specific_force_at_rest_level_is_minus_g_on_the_down_axis() -> None:
    f = specific_force_body(stationary().state_at(3.0))
    assert f == (0.0, 0.0, -STANDARD_GRAVITY_MPS2)
    f_local = specific_force_body(stationary().state_at(3.0), gravity_mps2=9.8035)
    assert f_local[2] == -9.8035


@pytest.mark.parametrize("grade", [0.08, -0.05])
def test_specific_force_on_a_grade_is_minus_gravity_rotated_into_the_body(grade: float) -> None:
    g = STANDARD_GRAVITY_MPS2
    # At rest: |f| = g, pointing up; the nose-up body sees +g sin(grade) forward.
    f = specific_force_body(stationary(grade_rad=grade).state_at(1.0))
    assert math.hypot(*f) == pytest.approx(g, rel=1e-15)
    assert f[0] == pytest.approx(g * math.sin(grade))
    # Accelerating along the slope: rotate (a_along_slope along the slope) - gravity into the body.
    traj = trajectory_from_segments([SpeedChange(20.0, 2.0, 1.0), Straight(1000.0, grade_rad=grade)])
    state = traj.state_at(3.0)  # in the constant-acceleration phase: 2 m/s² horizontal
    assert state.accel_mps2 == pytest.approx(2.0)
    a_slope = state.accel_mps2 / math.cos(grade)
    # Level frame (horizontal fwd, right, down): acceleration along the slope is a_slope·(cos, 0, -sin).
    f_level = np.array([a_slope * math.cos(grade), 0.0, -a_slope * math.sin(grade) - g])
    pitch = np.array([[math.cos(grade), 0.0, -math.sin(grade)], [0.0, 1.0, 0.0],
                      [math.sin(grade), 0.0, math.cos(grade)]])
    np.testing.assert_allclose(specific_force_body(state), pitch @ f_level, atol=1e-12)


def test_angular_rate_on_a_grade_keeps_the_turn_about_the_vertical() -> None:
    traj = trajectory_from_segments([SpeedChange(8.0), Arc(25.0, 6.0, "right", grade_rad=0.1)])
    state = traj.state_at(20.0)
    p, q, r = angular_rate_body(state)
    assert math.hypot(p, q, r) == pytest.approx(8.0 / 25.0)
    # The body down axis (sin θ, 0, cos θ) in level axes, dotted with (0, 0, ω).
    assert r == pytest.approx(8.0 / 25.0 * math.cos(0.1))
    assert p == pytest.approx(-8.0 / 25.0 * math.sin(0.1))


def test_board_misalignment_matrix_is_a_rotation_with_the_documented_yaw_sign() -> None:
    inst = BoardInstallation(yaw_misalignment_rad=0.02, pitch_misalignment_rad=-0.01, roll_misalignment_rad=0.03)
    c = inst.body_to_board()
    np.testing.assert_allclose(c @ c.T, np.eye(3), atol=1e-15)
    assert np.linalg.det(c) == pytest.approx(1.0)
    yaw_only = BoardInstallation(yaw_misalignment_rad=0.02).body_to_board()
    # The board's x axis is turned right of forward: vehicle forward shows on the board's -y.
    np.testing.assert_allclose(yaw_only @ [1.0, 0.0, 0.0], [math.cos(0.02), -math.sin(0.02), 0.0])
    with pytest.raises(TrajectoryError, match=r"^yaw_misalignment_rad must be <= 0\.5, not 2\.0$"):
        BoardInstallation(yaw_misalignment_rad=2.0)
    assert inst.temperature_c(100.0) == 25.0


# --------------------------------------------------------------------------- geodesy


def _ecef(lat_deg: float, lon_deg: float, alt_m: float) -> np.ndarray:
    a = 6378137.0
    f = 1 / 298.257223563
    e2 = f * (2 - f)
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    n = a / math.sqrt(1 - e2 * math.sin(lat) ** 2)
    return np.array([(n + alt_m) * math.cos(lat) * math.cos(lon), (n + alt_m) * math.cos(lat) * math.sin(lon),
                     (n * (1 - e2) + alt_m) * math.sin(lat)])


@pytest.mark.parametrize("north, east", [(100.0, 0.0), (0.0, 100.0), (-70.0, 70.0), (1000.0, 0.0)])
def test_ned_offsets_are_true_distances_on_the_ellipsoid(north: float, east: float) -> None:
    lat, lon, alt = ned_to_geodetic(north, east)
    assert alt == SOFIA.alt_m
    chord = float(np.linalg.norm(_ecef(lat, lon, alt) - _ecef(SOFIA.lat_deg, SOFIA.lon_deg, SOFIA.alt_m)))
    distance = math.hypot(north, east)
    # Arc and chord differ by d³/(24 R²) (2e-5 m at 1 km); the map's own scale error is < 1e-5 at 1 km north.
    assert chord == pytest.approx(distance, abs=max(1e-3, 1e-5 * distance))
    # Direction: north moves latitude only, east longitude only.
    assert (lat > SOFIA.lat_deg) == (north > 0) or north == 0
    assert (lon > SOFIA.lon_deg) == (east > 0) or east == 0


@settings(max_examples=200)
@given(st.floats(-5000, 5000), st.floats(-5000, 5000), st.floats(-100, 100))
def test_geodetic_round_trip(north: float, east: float, down: float) -> None:
    lat, lon, alt = ned_to_geodetic(north, east, down)
    n2, e2, d2 = geodetic_to_ned(lat, lon, alt)
    assert (n2, e2, d2) == pytest.approx((north, east, down), abs=1e-8)


def test_geodetic_arrays_and_antimeridian() -> None:
    origin = GeodeticOrigin(lat_deg=-10.0, lon_deg=179.9995, alt_m=0.0)
    lat, lon, alt = ned_to_geodetic(np.array([0.0, 10.0]), np.array([0.0, 200.0]), 0.0, origin)
    assert lon[1] < -179.99  # crossed the antimeridian, wrapped
    n, e, d = geodetic_to_ned(lat, lon, alt, origin)
    np.testing.assert_allclose(e, [0.0, 200.0], atol=1e-6)
    # One arc-minute of latitude is about one nautical mile (1852 m, 1843..1862 m on WGS-84).
    n_min, _, _ = geodetic_to_ned(SOFIA.lat_deg + 1 / 60, SOFIA.lon_deg, SOFIA.alt_m)
    assert 1843.0 < n_min < 1862.0
    with pytest.raises(GeodeticError, match=r"^origin lat_deg must be <= 89\.0, not 90\.0$"):
        GeodeticOrigin(lat_deg=90.0)
    with pytest.raises(GeodeticError, match=r"^latitude must be finite and within \[-90, 90\] degrees, not 91\.0$"):
        geodetic_to_ned(91.0, 0.0, 0.0)

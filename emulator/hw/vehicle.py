"""Vehicle truth: planar motion of a land vehicle, its specific force and turn rate, geodesy.

Frames and sign conventions
---------------------------
* **Navigation frame**: local NED. ``north_m`` and ``east_m`` are metres from the geodetic
  origin (:class:`GeodeticOrigin`, default a point in Sofia near TU Sofia). Down is not
  modelled, except that the road grade tilts the vehicle.
* **Body frame**: forward-right-down (x forward, y right, z down), fixed to the vehicle.
  A land vehicle does not slip sideways in this model, so body x points along the
  direction of travel.
* ``course_rad``: direction of travel in radians from north, clockwise positive, wrapped
  to [0, 2π), as a GPS receiver reports course over ground. A vehicle at rest keeps the
  heading of the path it stands on.
* ``curvature_per_m`` (κ): positive when the path turns right (clockwise seen from above).
  ``lateral_accel_mps2 = v² κ``, positive to the right (towards the centre of a right
  turn); ``yaw_rate_radps = v κ``, positive clockwise seen from above, i.e. right-handed
  about the down axis, as the gyro's sign convention expects.
* ``grade_rad``: road grade, positive when the road climbs in the direction of travel (the
  body pitches nose up by the grade).
* ``speed_mps``, ``accel_mps2`` and ``distance_m`` are *horizontal* (what a GPS receiver
  calls ground speed), so the grade never changes where the vehicle is on the map.

Specific force
--------------
An accelerometer reads specific force f = a - g_vec, where g_vec points down with
magnitude g: at rest on level ground the down axis reads f_down = -g (an accelerometer
whose sensitive axis points down reads -1 g) and the forward and right axes read 0. On a
constant grade θ with horizontal acceleration a the vehicle accelerates along the slope
at a / cos θ, and (derived in :func:`specific_force_body`)

    f_forward = a / cos θ + g sin θ,   f_right = v² κ,   f_down = -g cos θ.

Motion
------
A :class:`Trajectory` is a :class:`Path` (straights and circular arcs parameterised by
horizontal arc length s, with heading(s) and curvature(s)) driven along by a
:class:`SpeedProfile` (speed v(t) >= 0 made of constant-jerk pieces, so s(t), v(t) and
a(t) are exact polynomials). Both can repeat periodically (the stadium's laps and its
alternating speeds), so a trajectory is defined for every t >= 0 with memory independent
of run length. Before t = 0 the vehicle stands where it is at t = 0 (it always starts at
rest), so a sensor filter's group delay never asks about undefined times.

Build trajectories with :func:`stadium` (the paper's track), :func:`stationary` (parked) or
:func:`trajectory_from_segments` (a driving script of :class:`Straight`, :class:`Arc`,
:class:`SpeedChange` and :class:`Stop`). Query one instant with
:meth:`Trajectory.state_at` (pure Python, about 5 µs) or many with
:meth:`Trajectory.states` (numpy, searchsorted over precomputed piece boundaries).

Times here are float seconds (``t_s``): the vehicle is physics at the edge of the
simulation; the kernel's integer picoseconds are converted by the caller.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from emulator.hw.errors import GeodeticError, HardwareTypeError, TrajectoryError, require_real
from emulator.sim.clock import TemperatureProfile

__all__ = [
    "STANDARD_GRAVITY_MPS2",
    "VehicleState",
    "VehicleStates",
    "Straight",
    "Arc",
    "SpeedChange",
    "Stop",
    "Segment",
    "Path",
    "SpeedProfile",
    "Trajectory",
    "jerk_limited_transition",
    "trajectory_from_segments",
    "stadium",
    "stationary",
    "specific_force_body",
    "angular_rate_body",
    "BoardInstallation",
    "GeodeticOrigin",
    "SOFIA",
    "ned_to_geodetic",
    "geodetic_to_ned",
]

STANDARD_GRAVITY_MPS2 = 9.80665
"""Standard gravity (m/s²): the default magnitude of gravity and the datasheets' "g"."""

_TWO_PI = 2.0 * math.pi
# Tolerance (m) when a speed change or stop must begin exactly where the path so far ends:
# the builder's own float arithmetic, not a user-visible slack.
_POSITION_EPS_M = 1e-6

FloatArray = NDArray[np.float64]


# --------------------------------------------------------------------------- states


@dataclass(frozen=True)
class VehicleState:
    """The vehicle's truth at one instant (units in the names; signs in the module docstring)."""

    t_s: float
    north_m: float
    east_m: float
    distance_m: float
    """Horizontal path length driven since t = 0 (m)."""
    speed_mps: float
    accel_mps2: float
    """Along-track horizontal acceleration dv/dt (m/s²)."""
    course_rad: float
    """Direction of travel, radians from north, clockwise positive, in [0, 2π)."""
    curvature_per_m: float
    lateral_accel_mps2: float
    yaw_rate_radps: float
    grade_rad: float


@dataclass(frozen=True)
class VehicleStates:
    """The same quantities as :class:`VehicleState`, as float64 arrays of one shape."""

    t_s: FloatArray
    north_m: FloatArray
    east_m: FloatArray
    distance_m: FloatArray
    speed_mps: FloatArray
    accel_mps2: FloatArray
    course_rad: FloatArray
    curvature_per_m: FloatArray
    lateral_accel_mps2: FloatArray
    yaw_rate_radps: FloatArray
    grade_rad: FloatArray


# --------------------------------------------------------------------------- segments


Direction = Literal["left", "right"]


@dataclass(frozen=True)
class Straight:
    """A straight stretch of ``length_m`` (> 0, horizontal metres) at ``grade_rad``."""

    length_m: float
    grade_rad: float = 0.0


@dataclass(frozen=True)
class Arc:
    """A circular arc of ``radius_m`` (> 0) turning by ``angle_rad`` (> 0) to ``direction``.

    ``"right"`` turns clockwise seen from above (course increases, curvature +1/R),
    ``"left"`` counter-clockwise.
    """

    radius_m: float
    angle_rad: float
    direction: Direction
    grade_rad: float = 0.0


@dataclass(frozen=True)
class SpeedChange:
    """Change speed to ``target_mps`` (>= 0), jerk-limited, beginning where the path so far ends.

    The acceleration rises at ``max_jerk_mps3`` to at most ``max_accel_mps2``, holds, and
    falls back to 0 at the target speed (:func:`jerk_limited_transition`). It continues
    over the geometry that follows. The previous speed change must be complete by then.
    """

    target_mps: float
    max_accel_mps2: float = 1.0
    max_jerk_mps3: float = 0.5


@dataclass(frozen=True)
class Stop:
    """Come to rest exactly where the path so far ends, then stand for ``duration_s``.

    Braking (jerk-limited, at most ``max_decel_mps2``) begins a braking distance before
    the stop point. At rest (as at t = 0) a Stop just waits: ``Stop(5.0)`` first in a
    script is a 5 s start delay. The speed held before is taken up again when geometry
    follows (:func:`trajectory_from_segments`).
    """

    duration_s: float
    max_decel_mps2: float = 1.5
    max_jerk_mps3: float = 1.0


Segment = Straight | Arc | SpeedChange | Stop
_RESUME = SpeedChange(0.0)  # the ramp a Stop resumes its speed with: SpeedChange's defaults


def _grade(name: str, value: object) -> float:
    # Beyond ±0.5 rad (27°) no road is drivable; a bigger number is a unit mistake (degrees?).
    return require_real(name, value, low=-0.5, high=0.5, error=TrajectoryError)


# --------------------------------------------------------------------------- path


def _element_geometry(where: str, element: object) -> tuple[float, float, float]:
    """Validate a Straight or Arc; return (length_m, curvature_per_m, grade_rad)."""
    if isinstance(element, Straight):
        length = require_real(f"length_m of {where}", element.length_m,
                              low=0.0, low_open=True, error=TrajectoryError)
        kappa = 0.0
    elif isinstance(element, Arc):
        radius = require_real(f"radius_m of {where}", element.radius_m,
                              low=0.0, low_open=True, error=TrajectoryError)
        angle = require_real(f"angle_rad of {where}", element.angle_rad,
                             low=0.0, low_open=True, error=TrajectoryError)
        if element.direction not in ("left", "right"):
            raise TrajectoryError(f"direction of {where} must be 'left' or 'right', not {element.direction!r}")
        kappa = 1.0 / radius if element.direction == "right" else -1.0 / radius
        length = radius * angle
    else:
        raise HardwareTypeError(f"{where} must be a Straight or an Arc, not {element!r}")
    return length, kappa, _grade(f"grade_rad of {where}", element.grade_rad)


def _sinc_half(x: float) -> float:
    """sin(x/2)/(x/2), exact to rounding also near 0 (series below 1e-4)."""
    h = 0.5 * x
    if abs(h) < 1e-4:
        return 1.0 - h * h / 6.0
    return math.sin(h) / h


class Path:
    """Planar path by horizontal arc length: straights and arcs, optionally repeating.

    Element k starts at arc length ``s_k`` at (north, east, course) computed by exact
    integration of the elements before it. Inside an element of curvature κ, with
    d = s - s_k and χ_k the course at its start:

        χ(s) = χ_k + κ d
        north(s) = north_k + d cos(χ_k + κd/2) · sinc(κd/2)
        east(s)  = east_k  + d sin(χ_k + κd/2) · sinc(κd/2)

    (the chord form of the circle, sinc(x) = sin x / x), which also covers straights
    (κ = 0) without a special case and loses no digits on large radii.

    With ``repeat=True`` the path repeats every ``length_m`` (the stadium's laps); its end
    course must then equal its start course modulo 2π, and each repetition is the first
    shifted by the (end - start) offset. Otherwise it continues past its end as a straight
    line at the final course and grade, so any distance is defined.

    Raises:
        TrajectoryError: an element's value is out of range, the path is empty, or a
            repeating path does not end at its start course.
        HardwareTypeError: an element is not a :class:`Straight` or :class:`Arc`.
    """

    def __init__(
        self,
        elements: Sequence[Straight | Arc],
        *,
        start_north_m: float = 0.0,
        start_east_m: float = 0.0,
        start_course_rad: float = 0.0,
        repeat: bool = False,
    ) -> None:
        n = require_real("start_north_m", start_north_m, error=TrajectoryError)
        e = require_real("start_east_m", start_east_m, error=TrajectoryError)
        chi = require_real("start_course_rad", start_course_rad, error=TrajectoryError)
        if not elements:
            raise TrajectoryError("a path needs at least one Straight or Arc element")
        s0: list[float] = []
        n0: list[float] = []
        e0: list[float] = []
        chi0: list[float] = []
        kappa: list[float] = []
        grade: list[float] = []
        s = 0.0
        for i, element in enumerate(elements):
            length, k, g = _element_geometry(f"path element {i}", element)
            s0.append(s)
            n0.append(n)
            e0.append(e)
            chi0.append(chi)
            kappa.append(k)
            grade.append(g)
            sinc = _sinc_half(k * length)
            mid = chi + 0.5 * k * length
            n += length * math.cos(mid) * sinc
            e += length * math.sin(mid) * sinc
            chi += k * length
            s += length
        self.length_m: float = s
        """Total length of one pass over the elements (m)."""
        self.repeat: bool = bool(repeat)
        self.end_north_m, self.end_east_m, self.end_course_rad = n, e, chi
        if self.repeat:
            turns = (chi - chi0[0]) / _TWO_PI
            if abs(turns - round(turns)) > 1e-9:
                raise TrajectoryError(
                    f"a repeating path must end at its start course modulo 2π; it turns by "
                    f"{chi - chi0[0]!r} rad")
            self._offset = (n - n0[0], e - e0[0], chi - chi0[0])
        else:
            # The straight continuation past the end, so that every distance is defined.
            s0.append(s)
            n0.append(n)
            e0.append(e)
            chi0.append(chi)
            kappa.append(0.0)
            grade.append(grade[-1])
            self._offset = (0.0, 0.0, 0.0)
        self._s0 = s0
        self._n0, self._e0, self._chi0, self._kappa, self._grade = n0, e0, chi0, kappa, grade
        self._s0_a = np.array(s0)
        self._n0_a = np.array(n0)
        self._e0_a = np.array(e0)
        self._chi0_a = np.array(chi0)
        self._kappa_a = np.array(kappa)
        self._grade_a = np.array(grade)

    def pose_at(self, s_m: float) -> tuple[float, float, float, float, float]:
        """(north_m, east_m, course_rad unwrapped, curvature_per_m, grade_rad) at arc length ``s_m``.

        ``s_m`` below 0 is treated as 0 (the vehicle never reverses).
        """
        s = s_m if s_m > 0.0 else 0.0
        laps = 0.0
        if self.repeat:
            laps = math.floor(s / self.length_m)
            s -= laps * self.length_m
        k = bisect.bisect_right(self._s0, s) - 1
        d = s - self._s0[k]
        kappa = self._kappa[k]
        chi0 = self._chi0[k]
        sinc = _sinc_half(kappa * d)
        mid = chi0 + 0.5 * kappa * d
        dn, de, dchi = self._offset
        north = self._n0[k] + d * math.cos(mid) * sinc + laps * dn
        east = self._e0[k] + d * math.sin(mid) * sinc + laps * de
        return north, east, chi0 + kappa * d + laps * dchi, kappa, self._grade[k]

    def poses(self, s_m: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """Vectorised :meth:`pose_at`: arrays of north, east, unwrapped course, curvature, grade."""
        s = np.maximum(np.asarray(s_m, dtype=np.float64), 0.0)
        if self.repeat:
            laps = np.floor(s / self.length_m)
            s = s - laps * self.length_m
        else:
            laps = np.zeros_like(s)
        k = np.searchsorted(self._s0_a, s, side="right") - 1
        d = s - self._s0_a[k]
        kappa = self._kappa_a[k]
        chi0 = self._chi0_a[k]
        x = kappa * d
        # np.sinc(u) = sin(πu)/(πu), so sin(x/2)/(x/2) = np.sinc(x / 2π).
        sinc = np.sinc(x / _TWO_PI)
        mid = chi0 + 0.5 * x
        dn, de, dchi = self._offset
        north = self._n0_a[k] + d * np.cos(mid) * sinc + laps * dn
        east = self._e0_a[k] + d * np.sin(mid) * sinc + laps * de
        return north, east, chi0 + x + laps * dchi, kappa, self._grade_a[k]


# --------------------------------------------------------------------------- speed


def jerk_limited_transition(
    v0_mps: float, v1_mps: float, max_accel_mps2: float, max_jerk_mps3: float
) -> list[tuple[float, float]]:
    """Pieces (duration_s, jerk_mps3) taking the speed from ``v0_mps`` to ``v1_mps``.

    Acceleration starts and ends at 0. With Δv = |v1 - v0|, a = max_accel, j = max_jerk:
    if Δv >= a²/j the profile is a trapezoid in acceleration (ramp for a/j s, hold a for
    Δv/a - a/j s, ramp down for a/j s); otherwise a triangle peaking at sqrt(Δv·j) after
    sqrt(Δv/j) s. The acceleration profile is symmetric, so the distance covered is
    exactly (v0 + v1)/2 times the total duration. Empty when v0 == v1 (or differs from it by so
    little that the ramp's duration underflows to 0).
    """
    dv = v1_mps - v0_mps
    if dv == 0.0:
        return []
    sign = 1.0 if dv > 0.0 else -1.0
    mag = abs(dv)
    if mag >= max_accel_mps2 * max_accel_mps2 / max_jerk_mps3:
        t_jerk = max_accel_mps2 / max_jerk_mps3
        t_hold = mag / max_accel_mps2 - t_jerk
    else:
        t_jerk = math.sqrt(mag / max_jerk_mps3)
        t_hold = 0.0
    if t_jerk <= 0.0:  # a difference so small (subnormal) that its ramp underflows to no time
        return []
    pieces = [(t_jerk, sign * max_jerk_mps3)]
    if t_hold > 0.0:
        pieces.append((t_hold, 0.0))
    pieces.append((t_jerk, -sign * max_jerk_mps3))
    return pieces


class _ProfileBuilder:
    """Appends constant-jerk pieces from the current (t, s, v, a) state."""

    def __init__(self) -> None:
        self.t0: list[float] = []
        self.s0: list[float] = []
        self.v0: list[float] = []
        self.a0: list[float] = []
        self.jerk: list[float] = []
        self.t = 0.0
        self.s = 0.0
        self.v = 0.0
        self.a = 0.0

    def piece(self, duration_s: float, jerk_mps3: float) -> None:
        if duration_s <= 0.0:
            return
        self.t0.append(self.t)
        self.s0.append(self.s)
        self.v0.append(self.v)
        self.a0.append(self.a)
        self.jerk.append(jerk_mps3)
        d = duration_s
        self.s += self.v * d + self.a * d * d / 2.0 + jerk_mps3 * d * d * d / 6.0
        self.v += self.a * d + jerk_mps3 * d * d / 2.0
        self.a += jerk_mps3 * d
        self.t += d

    def hold(self, duration_s: float) -> None:
        self.piece(duration_s, 0.0)

    def ramp(self, v1_mps: float, max_accel_mps2: float, max_jerk_mps3: float) -> None:
        for duration, jerk in jerk_limited_transition(self.v, v1_mps, max_accel_mps2, max_jerk_mps3):
            self.piece(duration, jerk)
        # Snap away the rounding of the integration so the next piece starts clean.
        self.v = v1_mps
        self.a = 0.0


class SpeedProfile:
    """Speed v(t) >= 0 of constant-jerk pieces; s(t), v(t), a(t) exact cubics per piece.

    Piece k starts at ``t_k`` with (s_k, v_k, a_k) and jerk j_k; with d = t - t_k:
    s = s_k + v_k d + a_k d²/2 + j_k d³/6, v = v_k + a_k d + j_k d²/2, a = a_k + j_k d.
    The last piece extends for ever (it has jerk 0 and acceleration 0 unless the profile
    repeats). With ``repeat_from`` set, the pieces from that index on form one period P
    that repeats for ever, each repetition adding the period's distance. Times before 0
    are treated as 0. Build with :func:`trajectory_from_segments` or :func:`stadium`.
    """

    def __init__(self, builder: _ProfileBuilder, *, repeat_from: int | None = None) -> None:
        if not builder.t0 or repeat_from is None:
            # Close with a piece of constant speed lasting for ever.
            builder.t0.append(builder.t)
            builder.s0.append(builder.s)
            builder.v0.append(builder.v)
            builder.a0.append(0.0)
            builder.jerk.append(0.0)
            repeat_from = None
        self._t0, self._s0, self._v0 = builder.t0, builder.s0, builder.v0
        self._a0, self._j = builder.a0, builder.jerk
        self._repeat_from = repeat_from
        if repeat_from is not None:
            self._t_rep = builder.t0[repeat_from]
            self._period = builder.t - self._t_rep
            self._s_per_period = builder.s - builder.s0[repeat_from]
        else:
            # Never reached: t >= inf is false for every finite t.
            self._t_rep = math.inf
            self._period = math.inf
            self._s_per_period = 0.0
        self._t0_a = np.array(self._t0)
        self._s0_a = np.array(self._s0)
        self._v0_a = np.array(self._v0)
        self._a0_a = np.array(self._a0)
        self._j_a = np.array(self._j)

    @property
    def period_s(self) -> float | None:
        """Length of the repeating period (s), or None for a profile that does not repeat."""
        return None if self._t_rep == math.inf else self._period

    @property
    def piece_starts_s(self) -> tuple[float, ...]:
        """Start time of every stored piece (s); a repeating profile repeats the tail ones."""
        return tuple(self._t0)

    def at(self, t_s: float) -> tuple[float, float, float]:
        """(distance_m, speed_mps, accel_mps2) at ``t_s`` seconds."""
        t = t_s if t_s > 0.0 else 0.0
        s_offset = 0.0
        if t >= self._t_rep:
            n = math.floor((t - self._t_rep) / self._period)
            t -= n * self._period
            s_offset = n * self._s_per_period
        k = bisect.bisect_right(self._t0, t) - 1
        d = t - self._t0[k]
        v0, a0, j = self._v0[k], self._a0[k], self._j[k]
        s = self._s0[k] + d * (v0 + d * (a0 / 2.0 + d * j / 6.0)) + s_offset
        v = v0 + d * (a0 + d * j / 2.0)
        # Rounding at the end of a braking ramp can leave -1e-16 m/s; the vehicle never reverses.
        return s, (v if v > 0.0 else 0.0), a0 + j * d

    def evaluate(self, t_s: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Vectorised :meth:`at`: arrays of distance_m, speed_mps, accel_mps2."""
        t = np.maximum(np.asarray(t_s, dtype=np.float64), 0.0)
        s_offset = np.zeros_like(t)
        if self._t_rep != math.inf:
            n = np.where(t >= self._t_rep, np.floor((t - self._t_rep) / self._period), 0.0)
            t = t - n * self._period
            s_offset = n * self._s_per_period
        k = np.searchsorted(self._t0_a, t, side="right") - 1
        d = t - self._t0_a[k]
        v0, a0, j = self._v0_a[k], self._a0_a[k], self._j_a[k]
        s = self._s0_a[k] + d * (v0 + d * (a0 / 2.0 + d * j / 6.0)) + s_offset
        v = np.maximum(v0 + d * (a0 + d * j / 2.0), 0.0)
        return s, v, a0 + j * d


# --------------------------------------------------------------------------- trajectory


class Trajectory:
    """A path driven along by a speed profile: the vehicle's truth at any time t_s >= 0.

    Stateless and deterministic; safe to query in any order, as often as needed.
    """

    def __init__(self, path: Path, speed: SpeedProfile) -> None:
        if not isinstance(path, Path):
            raise HardwareTypeError(f"path must be a Path, not {path!r}")
        if not isinstance(speed, SpeedProfile):
            raise HardwareTypeError(f"speed must be a SpeedProfile, not {speed!r}")
        self.path = path
        self.speed = speed

    def state_at(self, t_s: float) -> VehicleState:
        """The vehicle's state at ``t_s`` seconds (before 0: the state at 0)."""
        s, v, a = self.speed.at(t_s)
        north, east, chi, kappa, grade = self.path.pose_at(s)
        return VehicleState(
            t_s=float(t_s), north_m=north, east_m=east, distance_m=s, speed_mps=v,
            accel_mps2=a, course_rad=chi % _TWO_PI, curvature_per_m=kappa,
            lateral_accel_mps2=v * v * kappa, yaw_rate_radps=v * kappa, grade_rad=grade,
        )

    def states(self, t_s: ArrayLike) -> VehicleStates:
        """The states at every time of ``t_s`` (seconds, any shape), as arrays of that shape."""
        t = np.asarray(t_s, dtype=np.float64)
        s, v, a = self.speed.evaluate(t)
        north, east, chi, kappa, grade = self.path.poses(s)
        return VehicleStates(
            t_s=t, north_m=north, east_m=east, distance_m=s, speed_mps=v, accel_mps2=a,
            course_rad=np.mod(chi, _TWO_PI), curvature_per_m=kappa,
            lateral_accel_mps2=v * v * kappa, yaw_rate_radps=v * kappa, grade_rad=grade,
        )


def trajectory_from_segments(
    segments: Sequence[Segment],
    *,
    start_north_m: float = 0.0,
    start_east_m: float = 0.0,
    start_course_rad: float = 0.0,
) -> Trajectory:
    """Build a trajectory from a driving script, read in order.

    :class:`Straight` and :class:`Arc` add geometry. :class:`SpeedChange` begins a
    jerk-limited change of speed where the geometry so far ends; :class:`Stop` brings the
    vehicle to rest exactly there and waits, then resumes the speed held before it (with
    :class:`SpeedChange`'s default ramp) when more geometry follows, unless a
    :class:`SpeedChange` comes first and sets another. The vehicle starts at rest at t = 0 at the
    start point; after the script, it keeps its last speed (past the end of the path it
    drives straight on). Example, a city block with a traffic light::

        [Stop(5.0), SpeedChange(13.9), Straight(300.0), Stop(20.0), SpeedChange(8.0),
         Arc(15.0, math.pi / 2, "right"), Straight(200.0)]

    Raises:
        TrajectoryError: a value is out of range (with its segment index), a speed change
            or stop must begin before the previous one has ended (the message gives the
            distances), or the vehicle would stand still with path left to drive.
        HardwareTypeError: a segment is not one of the four types.
    """
    if not segments:
        raise TrajectoryError("a segment list needs at least one Straight or Arc")
    geometry: list[Straight | Arc] = []
    builder = _ProfileBuilder()
    path_end_m = 0.0
    # the speed a Stop left: taken up again (SpeedChange's default ramp) when geometry
    # follows, unless a SpeedChange says otherwise first
    resume_mps: float | None = None
    for i, seg in enumerate(segments):
        if isinstance(seg, (Straight, Arc)):
            if resume_mps is not None:
                builder.ramp(resume_mps, _RESUME.max_accel_mps2, _RESUME.max_jerk_mps3)
                resume_mps = None
            geometry.append(seg)
            path_end_m += _element_geometry(f"segment {i}", seg)[0]
        elif isinstance(seg, SpeedChange):
            target = require_real(f"target_mps of segment {i}", seg.target_mps, low=0.0, error=TrajectoryError)
            accel = require_real(f"max_accel_mps2 of segment {i}", seg.max_accel_mps2,
                                 low=0.0, low_open=True, error=TrajectoryError)
            jerk = require_real(f"max_jerk_mps3 of segment {i}", seg.max_jerk_mps3,
                                low=0.0, low_open=True, error=TrajectoryError)
            _drive_to(builder, path_end_m, i)
            builder.ramp(target, accel, jerk)
            resume_mps = None
        elif isinstance(seg, Stop):
            duration = require_real(f"duration_s of segment {i}", seg.duration_s, low=0.0, error=TrajectoryError)
            decel = require_real(f"max_decel_mps2 of segment {i}", seg.max_decel_mps2,
                                 low=0.0, low_open=True, error=TrajectoryError)
            jerk = require_real(f"max_jerk_mps3 of segment {i}", seg.max_jerk_mps3,
                                low=0.0, low_open=True, error=TrajectoryError)
            if builder.v > 0.0:
                resume_mps = builder.v
                pieces = jerk_limited_transition(builder.v, 0.0, decel, jerk)
                braking_m = 0.5 * builder.v * sum(d for d, _ in pieces)
                _drive_to(builder, path_end_m - braking_m, i, braking_m=braking_m)
                builder.ramp(0.0, decel, jerk)
                builder.s = path_end_m  # the stop point, exactly, not the integrated rounding
            else:
                _drive_to(builder, path_end_m, i)
            builder.hold(duration)
        else:
            raise HardwareTypeError(
                f"segment {i} must be a Straight, Arc, SpeedChange or Stop, not {seg!r}")
    if not geometry:
        raise TrajectoryError("a segment list needs at least one Straight or Arc")
    if builder.v == 0.0 and builder.s < path_end_m - _POSITION_EPS_M:
        raise TrajectoryError(
            f"the vehicle ends at rest at {builder.s!r} m but the path goes on to {path_end_m!r} m; "
            "add a SpeedChange or shorten the path")
    path = Path(geometry, start_north_m=start_north_m, start_east_m=start_east_m,
                start_course_rad=start_course_rad)
    return Trajectory(path, SpeedProfile(builder))


def _drive_to(builder: _ProfileBuilder, s_target_m: float, index: int, *, braking_m: float | None = None) -> None:
    """Hold the current speed until the vehicle reaches ``s_target_m`` (a speed event's start)."""
    gap = s_target_m - builder.s
    if gap < -_POSITION_EPS_M:
        if braking_m is not None:
            raise TrajectoryError(
                f"segment {index} (Stop): braking from {builder.v!r} m/s needs {braking_m!r} m but only "
                f"{s_target_m + braking_m - builder.s!r} m are left after the previous speed change; "
                "lengthen the path before the stop or brake harder")
        raise TrajectoryError(
            f"segment {index}: the previous speed change ends at {builder.s!r} m, after this one's start at "
            f"{s_target_m!r} m; lengthen the path between them")
    if gap <= _POSITION_EPS_M:
        return
    if builder.v == 0.0:
        raise TrajectoryError(
            f"segment {index}: the vehicle is at rest at {builder.s!r} m with path to drive up to "
            f"{s_target_m!r} m; add a SpeedChange before the geometry")
    builder.hold(gap / builder.v)


def stadium(
    *,
    straight_m: float = 84.39,
    radius_m: float = 36.5,
    direction: Literal["cw", "ccw"] = "cw",
    speeds_mps: Sequence[float] = (5.0, 10.0),
    hold_s: float = 20.0,
    start_delay_s: float = 5.0,
    max_accel_mps2: float = 1.0,
    max_jerk_mps3: float = 0.5,
    centre_north_m: float = 0.0,
    centre_east_m: float = 0.0,
    axis_azimuth_rad: float = 0.0,
) -> Trajectory:
    """The paper's stadium track, lapped for ever, with speeds that change along the way.

    Geometry: two straights of ``straight_m`` joined by two semicircles of ``radius_m``
    (defaults: the standard 400 m athletics track, lap 2·84.39 + 2π·36.5 = 398.12 m),
    centred on (``centre_north_m``, ``centre_east_m``) with the straights along
    ``axis_azimuth_rad`` (0: they run north-south, the bends are at the north and south
    ends). The start point P0 is the midpoint of the northern bend, on the track, as in
    the paper: ``straight_m/2 + radius_m`` north of the centre (before rotation by the
    axis azimuth). Default ``direction="cw"``: clockwise seen from above, so the vehicle
    leaves P0 heading east (course π/2) and every bend turns right (yaw rate +v/R,
    lateral acceleration +v²/R); ``"ccw"`` leaves heading west and turns left.

    Speed: at rest for ``start_delay_s`` (the EKF initialises from GPS once moving), then
    jerk-limited (``max_accel_mps2``, ``max_jerk_mps3``) up to ``speeds_mps[0]``; then for
    ever: hold ``hold_s``, change to the next speed of ``speeds_mps`` (cyclically). Speed
    changes make the accelerometer scale factor observable, which it is not at constant
    speed; a single speed gives constant-speed laps.

    Raises:
        TrajectoryError: a value out of range (the message names it).
    """
    straight = require_real("straight_m", straight_m, low=0.0, low_open=True, error=TrajectoryError)
    radius = require_real("radius_m", radius_m, low=0.0, low_open=True, error=TrajectoryError)
    if direction not in ("cw", "ccw"):
        raise TrajectoryError(f"direction must be 'cw' or 'ccw', not {direction!r}")
    if isinstance(speeds_mps, (str, bytes)) or not isinstance(speeds_mps, Sequence):
        raise HardwareTypeError(f"speeds_mps must be a sequence of speeds, not {speeds_mps!r}")
    if not speeds_mps:
        raise TrajectoryError("speeds_mps needs at least one speed")
    speeds = [require_real(f"speeds_mps[{i}]", v, low=0.0, low_open=True, error=TrajectoryError)
              for i, v in enumerate(speeds_mps)]
    hold = require_real("hold_s", hold_s, low=0.0, low_open=True, error=TrajectoryError)
    delay = require_real("start_delay_s", start_delay_s, low=0.0, error=TrajectoryError)
    accel = require_real("max_accel_mps2", max_accel_mps2, low=0.0, low_open=True, error=TrajectoryError)
    jerk = require_real("max_jerk_mps3", max_jerk_mps3, low=0.0, low_open=True, error=TrajectoryError)
    cn = require_real("centre_north_m", centre_north_m, error=TrajectoryError)
    ce = require_real("centre_east_m", centre_east_m, error=TrajectoryError)
    azimuth = require_real("axis_azimuth_rad", axis_azimuth_rad, error=TrajectoryError)

    turn: Direction = "right" if direction == "cw" else "left"
    reach = straight / 2.0 + radius
    start_n = cn + reach * math.cos(azimuth)
    start_e = ce + reach * math.sin(azimuth)
    start_course = azimuth + (math.pi / 2.0 if direction == "cw" else -math.pi / 2.0)
    half_turn = math.pi / 2.0
    path = Path(
        [Arc(radius, half_turn, turn), Straight(straight), Arc(radius, math.pi, turn),
         Straight(straight), Arc(radius, half_turn, turn)],
        start_north_m=start_n, start_east_m=start_e, start_course_rad=start_course % _TWO_PI,
        repeat=True,
    )

    builder = _ProfileBuilder()
    builder.hold(delay)
    builder.ramp(speeds[0], accel, jerk)
    repeat_from = len(builder.t0)
    for i in range(len(speeds)):
        builder.hold(hold)
        builder.ramp(speeds[(i + 1) % len(speeds)], accel, jerk)
    return Trajectory(path, SpeedProfile(builder, repeat_from=repeat_from))


def stationary(
    *,
    north_m: float = 0.0,
    east_m: float = 0.0,
    course_rad: float = 0.0,
    grade_rad: float = 0.0,
) -> Trajectory:
    """A vehicle parked for ever at (``north_m``, ``east_m``), facing ``course_rad``, on ``grade_rad``.

    For static tests and alignment scenarios: speed, acceleration and turn rate are 0 at
    every time; the accelerometers see only gravity.

    Raises:
        TrajectoryError: a value out of range.
    """
    path = Path([Straight(1.0, _grade("grade_rad", grade_rad))], start_north_m=north_m,
                start_east_m=east_m, start_course_rad=course_rad)
    return Trajectory(path, SpeedProfile(_ProfileBuilder()))


# --------------------------------------------------------------------------- forces and rates


@overload
def specific_force_body(state: VehicleState, gravity_mps2: float = ...) -> tuple[float, float, float]: ...
@overload
def specific_force_body(state: VehicleStates, gravity_mps2: float = ...) -> tuple[FloatArray, FloatArray, FloatArray]: ...


def specific_force_body(
    state: VehicleState | VehicleStates, gravity_mps2: float = STANDARD_GRAVITY_MPS2
) -> tuple[float, float, float] | tuple[FloatArray, FloatArray, FloatArray]:
    """Specific force (f_forward, f_right, f_down) in m/s² in the vehicle body frame.

    What ideal accelerometers along the body axes read: f = a - g_vec. At rest on level
    ground: (0, 0, -g). Derivation on a grade θ (body pitched nose-up by θ): in the level
    frame (horizontal along-track, right, down) the acceleration is (a, v²κ, -a tan θ)
    (the vehicle follows the slope) and gravity (0, 0, g); body forward is
    (cos θ, 0, -sin θ) and body down (sin θ, 0, cos θ) there, so
    f_forward = a cos θ + a tan θ sin θ + g sin θ = a / cos θ + g sin θ and
    f_down = a sin θ - a sin θ - g cos θ = -g cos θ. Grade changes between path elements
    are steps (no pitch-rate transient is modelled).
    """
    if isinstance(state, VehicleState):
        c, s = math.cos(state.grade_rad), math.sin(state.grade_rad)
        return (state.accel_mps2 / c + gravity_mps2 * s, state.lateral_accel_mps2, -gravity_mps2 * c)
    c_a, s_a = np.cos(state.grade_rad), np.sin(state.grade_rad)
    return (state.accel_mps2 / c_a + gravity_mps2 * s_a, state.lateral_accel_mps2.copy(), -gravity_mps2 * c_a)


@overload
def angular_rate_body(state: VehicleState) -> tuple[float, float, float]: ...
@overload
def angular_rate_body(state: VehicleStates) -> tuple[FloatArray, FloatArray, FloatArray]: ...


def angular_rate_body(
    state: VehicleState | VehicleStates,
) -> tuple[float, float, float] | tuple[FloatArray, FloatArray, FloatArray]:
    """Angular rate (p, q, r) in rad/s about the body forward, right and down axes.

    The vehicle turns at ω = v κ about the local vertical (positive clockwise seen from
    above). Pitched by the grade θ, the body sees r = ω cos θ about its down axis and
    p = -ω sin θ about its forward axis; q = 0 (the grade is constant within an element).
    """
    if isinstance(state, VehicleState):
        w = state.yaw_rate_radps
        return (-w * math.sin(state.grade_rad), 0.0, w * math.cos(state.grade_rad))
    w_a = state.yaw_rate_radps
    return (-w_a * np.sin(state.grade_rad), np.zeros_like(w_a), w_a * np.cos(state.grade_rad))


def _default_temperature() -> TemperatureProfile:
    return TemperatureProfile(25.0)


@dataclass(frozen=True)
class BoardInstallation:
    """How the inertial board sits in the vehicle: misalignment and temperature.

    The board frame (x, y, z) is the body frame (forward, right, down) turned by the
    Z-Y-X Euler angles ``yaw_misalignment_rad`` (about down; positive turns the board's x
    axis to the right of forward), then ``pitch_misalignment_rad`` (nose up), then
    ``roll_misalignment_rad`` (right side down). All default to 0 (board axes = body axes).
    ``temperature`` is the board temperature over time (°C vs s), constant 25 °C by default.

    Raises:
        TrajectoryError: an angle is out of ±0.5 rad (a larger value is a unit mistake).
        HardwareTypeError: ``temperature`` is not a TemperatureProfile.
    """

    yaw_misalignment_rad: float = 0.0
    pitch_misalignment_rad: float = 0.0
    roll_misalignment_rad: float = 0.0
    temperature: TemperatureProfile = field(default_factory=_default_temperature)

    def __post_init__(self) -> None:
        for name in ("yaw_misalignment_rad", "pitch_misalignment_rad", "roll_misalignment_rad"):
            require_real(name, getattr(self, name), low=-0.5, high=0.5, error=TrajectoryError)
        if not isinstance(self.temperature, TemperatureProfile):
            raise HardwareTypeError(f"temperature must be a TemperatureProfile, not {self.temperature!r}")

    def body_to_board(self) -> FloatArray:
        """Direction-cosine matrix C (3x3) with v_board = C @ v_body."""
        cy, sy = math.cos(self.yaw_misalignment_rad), math.sin(self.yaw_misalignment_rad)
        cp, sp = math.cos(self.pitch_misalignment_rad), math.sin(self.pitch_misalignment_rad)
        cr, sr = math.cos(self.roll_misalignment_rad), math.sin(self.roll_misalignment_rad)
        r_yaw = np.array([[cy, sy, 0.0], [-sy, cy, 0.0], [0.0, 0.0, 1.0]])
        r_pitch = np.array([[cp, 0.0, -sp], [0.0, 1.0, 0.0], [sp, 0.0, cp]])
        r_roll = np.array([[1.0, 0.0, 0.0], [0.0, cr, sr], [0.0, -sr, cr]])
        result: FloatArray = r_roll @ r_pitch @ r_yaw
        return result

    def temperature_c(self, t_s: float) -> float:
        """Board temperature (°C) at ``t_s`` seconds."""
        return self.temperature.at(t_s)


# --------------------------------------------------------------------------- geodesy

_WGS84_A_M = 6378137.0
_WGS84_F = 1.0 / 298.257223563
_WGS84_E2 = _WGS84_F * (2.0 - _WGS84_F)


@dataclass(frozen=True)
class GeodeticOrigin:
    """Origin of the local NED frame: WGS-84 latitude and longitude (degrees), altitude (m).

    Default: 42.65° N, 23.35° E, 550 m, near TU Sofia.

    Raises:
        GeodeticError: latitude beyond ±89° (the east scale 1/cos φ blows up) or longitude
            outside [-180, 180].
    """

    lat_deg: float = 42.65
    lon_deg: float = 23.35
    alt_m: float = 550.0

    def __post_init__(self) -> None:
        require_real("origin lat_deg", self.lat_deg, low=-89.0, high=89.0, error=GeodeticError)
        require_real("origin lon_deg", self.lon_deg, low=-180.0, high=180.0, error=GeodeticError)
        require_real("origin alt_m", self.alt_m, low=-1000.0, high=20000.0, error=GeodeticError)

    @property
    def meridian_radius_m(self) -> float:
        """WGS-84 meridian radius of curvature M at the origin latitude (m)."""
        s = math.sin(math.radians(self.lat_deg))
        return _WGS84_A_M * (1.0 - _WGS84_E2) / math.pow(1.0 - _WGS84_E2 * s * s, 1.5)

    @property
    def prime_vertical_radius_m(self) -> float:
        """WGS-84 prime-vertical radius of curvature N at the origin latitude (m)."""
        s = math.sin(math.radians(self.lat_deg))
        return _WGS84_A_M / math.sqrt(1.0 - _WGS84_E2 * s * s)


SOFIA = GeodeticOrigin()
"""The default origin: 42.65° N, 23.35° E, 550 m."""


@overload
def ned_to_geodetic(north_m: float, east_m: float, down_m: float = ...,
                    origin: GeodeticOrigin = ...) -> tuple[float, float, float]: ...
@overload
def ned_to_geodetic(north_m: FloatArray, east_m: FloatArray, down_m: float | FloatArray = ...,
                    origin: GeodeticOrigin = ...) -> tuple[FloatArray, FloatArray, FloatArray]: ...


def ned_to_geodetic(
    north_m: float | FloatArray,
    east_m: float | FloatArray,
    down_m: float | FloatArray = 0.0,
    origin: GeodeticOrigin = SOFIA,
) -> tuple[float, float, float] | tuple[FloatArray, FloatArray, FloatArray]:
    """Local NED (m) -> (latitude °, longitude °, altitude m), WGS-84.

    The map is the local tangent plane scaled by the WGS-84 radii of curvature at the
    origin: lat = lat0 + north/(M + h0), lon = lon0 + east/((N + h0) cos lat0),
    alt = h0 - down. It is exactly invertible (:func:`geodetic_to_ned`), keeps the
    vehicle at constant altitude, and is true to scale at the origin. Its distance error
    grows with the offset: the north scale is off by about 1.6e-6 per km of north offset
    (M varies with latitude), the east scale by tan(lat0)·(north offset)/R, about
    1.45e-4 per km of north offset at Sofia, so 1.5 mm over the stadium's 100 m and
    15 cm over 1 km. Use it within a few km of the origin.
    """
    h0 = origin.alt_m
    lat0 = math.radians(origin.lat_deg)
    k_n = 1.0 / (origin.meridian_radius_m + h0)
    k_e = 1.0 / ((origin.prime_vertical_radius_m + h0) * math.cos(lat0))
    lat = origin.lat_deg + np.degrees(np.asarray(north_m, dtype=np.float64) * k_n)
    lon = origin.lon_deg + np.degrees(np.asarray(east_m, dtype=np.float64) * k_e)
    lon = (lon + 180.0) % 360.0 - 180.0
    alt = h0 - np.asarray(down_m, dtype=np.float64)
    if np.ndim(lat) == 0 and np.ndim(lon) == 0 and np.ndim(alt) == 0:
        return float(lat), float(lon), float(alt)
    lat_a, lon_a, alt_a = np.broadcast_arrays(lat, lon, alt)
    return lat_a.astype(np.float64), lon_a.astype(np.float64), alt_a.astype(np.float64)


@overload
def geodetic_to_ned(lat_deg: float, lon_deg: float, alt_m: float,
                    origin: GeodeticOrigin = ...) -> tuple[float, float, float]: ...
@overload
def geodetic_to_ned(lat_deg: FloatArray, lon_deg: FloatArray, alt_m: float | FloatArray,
                    origin: GeodeticOrigin = ...) -> tuple[FloatArray, FloatArray, FloatArray]: ...


def geodetic_to_ned(
    lat_deg: float | FloatArray,
    lon_deg: float | FloatArray,
    alt_m: float | FloatArray,
    origin: GeodeticOrigin = SOFIA,
) -> tuple[float, float, float] | tuple[FloatArray, FloatArray, FloatArray]:
    """(latitude °, longitude °, altitude m) -> local NED (m); the inverse of :func:`ned_to_geodetic`.

    The longitude difference is wrapped to [-180°, 180°) so the antimeridian is harmless.

    Raises:
        GeodeticError: a latitude outside [-90°, 90°].
    """
    lat = np.asarray(lat_deg, dtype=np.float64)
    if np.any(~np.isfinite(lat)) or np.any(np.abs(lat) > 90.0):
        raise GeodeticError(f"latitude must be finite and within [-90, 90] degrees, not {lat_deg!r}")
    h0 = origin.alt_m
    lat0 = math.radians(origin.lat_deg)
    dlon = (np.asarray(lon_deg, dtype=np.float64) - origin.lon_deg + 180.0) % 360.0 - 180.0
    north = np.radians(lat - origin.lat_deg) * (origin.meridian_radius_m + h0)
    east = np.radians(dlon) * (origin.prime_vertical_radius_m + h0) * math.cos(lat0)
    down = h0 - np.asarray(alt_m, dtype=np.float64)
    if np.ndim(north) == 0 and np.ndim(east) == 0 and np.ndim(down) == 0:
        return float(north), float(east), float(down)
    n_a, e_a, d_a = np.broadcast_arrays(north, east, down)
    return n_a.astype(np.float64), e_a.astype(np.float64), d_a.astype(np.float64)

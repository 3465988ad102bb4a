"""Fixed-point primitives against exact rational arithmetic (fractions.Fraction).

Every expected value here is derived from first principles inside the test: the exact
rational result, rounded by the documented rule, clamped to the word range. A broken
variant of each rounding or narrowing rule is shown to fail the same checks.
"""

from __future__ import annotations

import math
import re
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from firmware_model import fixedpoint as fx

ROOT = Path(__file__).resolve().parent.parent
LO = -(2**31)
HI = 2**31 - 1
words = st.integers(min_value=LO, max_value=HI)
EXAMPLES = settings(max_examples=300, deadline=None, derandomize=True)


def clamp(v: int) -> tuple[int, int]:
    """(v clamped to the word range, 1 if it was clamped)."""
    if v > HI:
        return HI, 1
    if v < LO:
        return LO, 1
    return v, 0


def half_up(x: Fraction) -> int:
    """Round to nearest, ties toward +infinity."""
    return math.floor(x + Fraction(1, 2))


def half_away(x: Fraction) -> int:
    """Round to nearest, ties away from zero."""
    return half_up(x) if x >= 0 else -half_up(-x)


def ctx() -> fx.FixedContext:
    return fx.FixedContext()


# --- conversions -----------------------------------------------------------------------------------


@EXAMPLES
@given(st.fractions(min_value=-1000, max_value=1000), st.integers(min_value=0, max_value=20))
def test_to_fixed_is_within_half_an_lsb(value: Fraction, frac: int) -> None:
    raw = fx.to_fixed(value, frac)
    err = fx.to_fraction(raw, frac) - value
    assert -Fraction(1, 2 ** (frac + 1)) < err <= Fraction(1, 2 ** (frac + 1))


def test_to_fixed_ties_round_up_and_bounds_are_exact() -> None:
    assert fx.to_fixed(Fraction(1, 2), 0) == 1
    assert fx.to_fixed(Fraction(-1, 2), 0) == 0
    assert fx.to_fixed(Fraction(-3, 2), 0) == -1
    assert fx.to_fixed(0.1, 28) == 26843546  # 0.1 * 2**28 = 26843545.6 (the float's exact value)
    assert fx.to_fixed(Fraction(HI, 2**16), 16) == HI
    assert fx.to_fixed(-32768, 16) == LO
    with pytest.raises(fx.WordRangeError, match=r"^to_fixed: 32768 does not fit Q15\.16 \(allowed -32768\.0\.\.32767\.99998474121\)$"):
        fx.to_fixed(32768, 16)
    with pytest.raises(OverflowError):
        fx.to_fixed(Fraction(2**31 * 2 - 1, 2), 0)  # 2**31 - 0.5 rounds up to 2**31
    with pytest.raises(fx.FixedValueError, match=r"^to_fixed value must be finite, not nan$"):
        fx.to_fixed(float("nan"), 3)
    with pytest.raises(fx.FixedTypeError, match=r"^to_fixed value must be a number, not str$"):
        fx.to_fixed("1.0", 3)  # type: ignore[arg-type]


def test_q_format_table() -> None:
    assert fx.Q_SPEED >= 24
    assert fx.Q_SPEED.notation == "Q7.24"
    assert fx.Q_POSITION.notation == "Q15.16" and fx.Q_POSITION.max_value == Fraction(HI, 2**16)
    assert fx.Q_EXP_RATE.notation == "Q-5.36"
    assert fx.Q_EXP_RATE.to_fixed(-1 / 300) < 0 and fx.Q_EXP_RATE.to_fixed(-1 / 1000) != 0
    # The exponential-model rate keeps >= 24 significant bits over its documented range.
    assert abs(fx.Q_EXP_RATE.to_fixed(-1 / 1000)) >= 2**24
    assert fx.Q_UNIT.to_fixed(1.0) == 2**30  # 1.0 exact for sin/cos
    assert fx.mul(ctx(), 5, fx.Q_SPEED, 7, fx.Q_UNIT, fx.Q_SPEED) == 0  # a QFormat is its int
    doc = (ROOT / "docs" / "fixedpoint.md").read_text(encoding="utf-8")
    for q in fx.FORMATS:
        assert q.notation in doc, f"{q!r} missing from docs/fixedpoint.md"
    with pytest.raises(AttributeError):
        fx.Q_SPEED.name = "x"
    with pytest.raises(fx.QFormatError, match=r"^Q format fractional bits 63 outside -31\.\.62$"):
        fx.QFormat(63, "x", "1")


def test_covariance_scaling_keeps_small_variances() -> None:
    cov = np.diag([100.0, 4e-2, 1e-8])  # m^2, (m/s)^2, (rad/s)^2
    cov[0, 1] = cov[1, 0] = 1.0
    exps = [4, -2, -13]  # s_i = 2**e_i about each standard deviation
    p = fx.covariance_to_fixed(cov, exps)
    assert p[2, 2] > 2**29  # about 30 significant bits for a 1e-8 variance
    back = fx.covariance_from_fixed(p, exps)
    assert np.allclose(back, cov, rtol=1e-8, atol=0)
    with pytest.raises(fx.WordRangeError, match=re.escape(
            "covariance_to_fixed: P[0, 0] = 100.0 scaled by 2**-(0 + 0) is 100.0, outside Q1.30: "
            "raise exponents[0] or [0]")):
        fx.covariance_to_fixed(cov, [0, 0, 0])  # 100 does not fit Q1.30 unscaled
    assert f"{fx.Q_COV}" == "30"


# --- add, sub, neg, abs, convert ---------------------------------------------------------------------


@EXAMPLES
@given(words, words)
@example(HI, 1)
@example(LO, -1)
@example(HI, 0)
@example(LO, LO)
def test_add_sub_saturate_exactly_at_the_bounds(a: int, b: int) -> None:
    for op, exact in ((fx.add, a + b), (fx.sub, a - b)):
        c = ctx()
        want, sat = clamp(exact)
        assert op(c, a, b) == want
        assert c.saturations == sat
        assert c.counter.cycles == 3


@EXAMPLES
@given(words)
def test_neg_and_absolute(a: int) -> None:
    c = ctx()
    assert fx.neg(c, a) == clamp(-a)[0]
    assert fx.absolute(c, a) == clamp(abs(a))[0]
    assert c.saturations == (2 if a == LO else 0)
    assert c.saturations_by_op == ({"neg": 1, "absolute": 1} if a == LO else {})


@EXAMPLES
@given(words, st.integers(min_value=-4, max_value=40), st.integers(min_value=-32, max_value=31))
def test_convert_rounds_half_up_and_saturates(a: int, f_from: int, delta: int) -> None:
    c = ctx()
    exact = Fraction(a) * Fraction(2) ** delta
    want, sat = clamp(half_up(exact))
    assert fx.convert(c, a, f_from, f_from + delta) == want
    assert c.saturations == sat
    if not sat:
        assert abs(want - exact) <= Fraction(1, 2)


# --- multiply, accumulate, narrow ------------------------------------------------------------------

shifts = st.integers(min_value=0, max_value=62)


def check_mul(impl, a: int, b: int, s: int) -> list[str]:  # type: ignore[no-untyped-def]
    """Violations of the mul contract by ``impl`` (for the real one and broken ones)."""
    c = ctx()
    got = impl(c, a, s, b, 0, 0)
    exact = Fraction(a * b, 2**s)
    want, sat = clamp(half_up(exact))
    problems = []
    if got != want:
        problems.append(f"mul({a}, {b}) >> {s} = {got}, want {want}")
    if not sat and abs(got - exact) > Fraction(1, 2):
        problems.append(f"error {float(got - exact)} LSB above one half")
    if c.saturations != sat:
        problems.append(f"saturations {c.saturations}, want {sat}")
    return problems


@EXAMPLES
@given(words, words, shifts)
@example(65535, 65537, 1)  # (2**32 - 1) / 2 = 2**31 - 1/2: rounds up, saturates
@example(-(2**16), 2**15, 0)  # exactly -2**31: no saturation
@example(-(2**16), 2**15 + 1, 0)
@example(LO, LO, 31)  # 2**62 / 2**31 = 2**31: saturates
@example(LO, LO, 32)
def test_mul_matches_exact_rounding(a: int, b: int, s: int) -> None:
    assert check_mul(fx.mul, a, b, s) == []


def test_mul_formats_give_the_shift() -> None:
    c = ctx()
    v = fx.to_fixed(12.5, fx.Q_SPEED)
    half = fx.to_fixed(0.5, fx.Q_UNIT)
    assert fx.mul(c, v, fx.Q_SPEED, half, fx.Q_UNIT, fx.Q_SPEED) == fx.to_fixed(6.25, fx.Q_SPEED)
    with pytest.raises(fx.QFormatError, match=r"^mul: shift fa \+ fb - fr = -1 \(fa=0, fb=0, fr=1\) is outside 0\.\.62$"):
        fx.mul(c, 1, 0, 1, 0, 1)


def _mul_truncating(c: fx.FixedContext, a: int, fa: int, b: int, fb: int, fr: int) -> int:
    s = fa + fb - fr
    r, sat = clamp((a * b) >> s)  # floor instead of round to nearest
    c.saturations += sat
    return r


def _mul_16bit(c: fx.FixedContext, a: int, fa: int, b: int, fb: int, fr: int) -> int:
    s = fa + fb - fr
    r = (a * b + (1 << (s - 1) if s else 0)) >> s
    lo, hi = -(2**15), 2**15 - 1  # a 16-bit narrowing
    if r > hi or r < lo:
        c.saturations += 1
        return hi if r > hi else lo
    return r


def _mul_uncounted(c: fx.FixedContext, a: int, fa: int, b: int, fb: int, fr: int) -> int:
    s = fa + fb - fr
    return clamp((a * b + (1 << (s - 1) if s else 0)) >> s)[0]  # saturates but does not count


@pytest.mark.parametrize("broken", [_mul_truncating, _mul_16bit, _mul_uncounted])
def test_broken_mul_variants_are_caught(broken) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(7)
    cases = [(int(a), int(b), int(s)) for a, b, s in zip(rng.integers(LO, HI, 200), rng.integers(LO, HI, 200),
                                                          rng.integers(0, 63, 200))]
    failures = [p for a, b, s in cases for p in check_mul(broken, a, b, s)]
    assert failures, f"{broken.__name__} passed the check that must catch it"
    assert all(check_mul(fx.mul, a, b, s) == [] for a, b, s in cases)


@EXAMPLES
@given(st.lists(st.tuples(words, words), min_size=1, max_size=12), shifts)
def test_dot_mac_narrow_are_exact(pairs: list[tuple[int, int]], s: int) -> None:
    a = [x for x, _ in pairs]
    b = [y for _, y in pairs]
    exact = sum(x * y for x, y in pairs)
    rounded = exact + (1 << (s - 1) if s else 0)
    c = ctx()
    if not -(2**63) <= rounded < 2**63:
        with pytest.raises(fx.AccumulatorOverflowError):
            fx.dot(c, a, s, b, 0, 0)
        return
    want, sat = clamp(half_up(Fraction(exact, 2**s)))
    assert fx.dot(c, a, s, b, 0, 0) == want
    assert c.saturations == sat
    c2 = ctx()
    acc = 0
    for x, y in pairs:
        acc = fx.mac(c2, acc, x, y)
    assert acc == exact
    assert fx.narrow(c2, acc, s) == want


def test_accumulator_overflow_is_detected_exactly_at_int64() -> None:
    c = ctx()
    assert fx.narrow(c, 2**63 - 1, 0) == HI and c.saturations == 1
    assert fx.narrow(c, -(2**63), 0) == LO
    assert fx.narrow(c, 2**63 - 2**29 - 1, 30) == HI  # + 2**29 rounding still fits int64
    with pytest.raises(fx.AccumulatorOverflowError, match=r"^narrow: 64-bit accumulator 9223372036317904896 \(\+ rounding 536870912\) is outside int64"):
        fx.narrow(c, 2**63 - 2**29, 30)
    with pytest.raises(OverflowError):
        fx.narrow(c, -(2**63) - 1, 0)
    # Three maximal products overflow int64 even though each fits: numpy int64 would wrap.
    with pytest.raises(fx.AccumulatorOverflowError):
        fx.dot(c, [LO] * 3, 31, [LO] * 3, 31, 31)
    wrapped = int((np.array([LO] * 3, dtype=np.int64) * np.array([LO] * 3, dtype=np.int64)).sum())
    assert wrapped != 3 * 2**62  # why the module never sums in plain int64


# --- division, reciprocal, square root ------------------------------------------------------------


@EXAMPLES
@given(words, words, st.integers(min_value=0, max_value=62))
@example(1, 2, 0)
@example(-1, 2, 0)
@example(3, 2, 0)
@example(LO, -1, 0)  # 2**31 saturates
@example(HI, 1, 1)
@example(1, 3, 62)
def test_div_rounds_half_away_and_saturates(n: int, d: int, k: int) -> None:
    assume(d != 0)
    c = ctx()
    exact = Fraction(n * 2**k, d)
    want, sat = clamp(half_away(exact))
    assert fx.div(c, n, 0, d, 0, k) == want
    assert c.saturations == sat
    if not sat:
        assert abs(want - exact) <= Fraction(1, 2)
    c2 = ctx()
    assert fx.recip(c2, d, 0, k) == clamp(half_away(Fraction(2**k, d)))[0]


def test_a_truncating_division_is_caught() -> None:
    def check(impl, n: int, d: int, k: int) -> bool:  # type: ignore[no-untyped-def]
        return bool(impl(n, d, k) == clamp(half_away(Fraction(n * 2**k, d)))[0])

    def truncating(n: int, d: int, k: int) -> int:
        q = abs(n * 2**k) // abs(d)  # no rounding
        return clamp(-q if (n < 0) != (d < 0) else q)[0]

    cases = [(1, 3, 31), (2, 3, 0), (-5, 7, 20), (123456789, -98765, 8)]
    assert not all(check(truncating, *c) for c in cases)
    assert all(check(lambda n, d, k: fx.div(ctx(), n, 0, d, 0, k), *c) for c in cases)


def test_div_examples_and_errors() -> None:
    c = ctx()
    assert fx.div(c, fx.to_fixed(1.0, 24), 24, fx.to_fixed(3.0, 24), 24, 30) == 357913941  # 2**30/3
    assert fx.div(c, fx.to_fixed(-1.0, 24), 24, fx.to_fixed(3.0, 24), 24, 30) == -357913941
    assert fx.recip(c, fx.to_fixed(0.25, 30), 30, 24) == 4 << 24
    with pytest.raises(fx.FixedZeroDivisionError, match=r"^div: division of 5 by zero$"):
        fx.div(c, 5, 0, 0, 0, 0)
    with pytest.raises(ZeroDivisionError):
        fx.recip(c, 0, 30, 30)
    with pytest.raises(fx.QFormatError, match=r"^div: shift fr \+ fd - fn = -1 \(fn=1, fd=0, fr=0\) is outside 0\.\.62$"):
        fx.div(c, 5, 1, 3, 0, 0)


@EXAMPLES
@given(words, st.integers(min_value=0, max_value=33))
def test_sqrt_within_half_an_lsb(x: int, j: int) -> None:
    c = ctx()
    got = fx.sqrt(c, x, 40 - j, 20)  # 2 fr - fx = j
    if x < 0:
        assert got == 0 and c.saturations == 1
        return
    n = x << j
    if got == HI and c.saturations:
        assert (2 * HI + 1) ** 2 <= 4 * n
        return
    # |got - sqrt(n)| <= 1/2  <=>  (2 got - 1)^2 <= 4 n <= (2 got + 1)^2, all exact integers
    assert max(2 * got - 1, 0) ** 2 <= 4 * n <= (2 * got + 1) ** 2
    assert c.saturations == 0


# --- trigonometry and binary angles ----------------------------------------------------------------

TWO_PI = 2 * math.pi


def angle_rad(a: int) -> float:
    return a * TWO_PI / 2**32


@EXAMPLES
@given(words)
@example(0)
@example(2**30)
@example(LO)
@example(HI)
def test_sin_cos_within_2e5(a: int) -> None:
    c = ctx()
    s, co = fx.sin(c, a), fx.cos(c, a)
    assert (s, co) == fx.sincos(c, a)
    assert abs(s / 2**30 - math.sin(angle_rad(a))) <= 2e-5
    assert abs(co / 2**30 - math.cos(angle_rad(a))) <= 2e-5
    assert -(2**30) <= s <= 2**30 and -(2**30) <= co <= 2**30


def test_sin_cos_worst_error_on_a_dense_grid() -> None:
    c = ctx()
    worst = 0.0
    for a in range(LO, HI, 2**32 // 20011):
        s, co = fx.sincos(c, a)
        th = angle_rad(a)
        worst = max(worst, abs(s / 2**30 - math.sin(th)), abs(co / 2**30 - math.cos(th)))
    assert worst < 5e-6, worst  # measured 4.7e-6: the interpolation error (2 pi / 1024)**2 / 8
    assert fx.sin(c, 2**30) == 2**30 and fx.cos(c, 0) == 2**30 and fx.sin(c, 0) == 0


def _worst_sin_error(sin_impl) -> float:  # type: ignore[no-untyped-def]
    return float(max(abs(sin_impl(a) / 2**30 - math.sin(angle_rad(a))) for a in range(LO, HI, 2**32 // 4099)))


def test_a_coarse_sine_table_fails_the_accuracy_check() -> None:
    # The broken variant: 64 entries per turn instead of 1024, same interpolation.
    coarse = [round(math.sin(TWO_PI * i / 64) * 2**30) for i in range(65)]

    def coarse_sin(a: int) -> int:
        u = a & 0xFFFFFFFF
        i, f = u >> 26, u & (2**26 - 1)
        return coarse[i] + (((coarse[i + 1] - coarse[i]) * f + 2**25) >> 26)

    assert _worst_sin_error(coarse_sin) > 2e-5  # about 1.2e-3
    assert _worst_sin_error(lambda a: fx.sin(ctx(), a)) <= 5e-6


def test_sin_table_is_exact_to_half_an_lsb() -> None:
    # The table is built with integer arithmetic; check it against libm (1e-16 relative).
    for i, v in enumerate(fx.SIN_TABLE):
        assert abs(v - math.sin(TWO_PI * i / 1024) * 2**30) <= 0.5 + 1e-6


def _atan2_error(y: int, x: int) -> float:
    got = angle_rad(fx.atan2(ctx(), y, x))
    return abs((got - math.atan2(y, x) + math.pi) % TWO_PI - math.pi)


@EXAMPLES
@given(words, words)
@example(0, LO)
@example(-1, LO)
@example(LO, LO)
@example(0, 1)
def test_atan2_within_2e5(y: int, x: int) -> None:
    assume(x != 0 or y != 0)
    assert _atan2_error(y, x) <= 2e-5


@EXAMPLES
@given(st.integers(min_value=-50, max_value=50), st.integers(min_value=-50, max_value=50))
def test_atan2_small_vectors_are_normalised(y: int, x: int) -> None:
    assume(x != 0 or y != 0)
    assert _atan2_error(y, x) <= 2e-5


def test_atan2_of_zero_is_zero() -> None:
    assert fx.atan2(ctx(), 0, 0) == 0


@EXAMPLES
@given(words, words)
def test_binary_angle_wrap_is_exact(a: int, b: int) -> None:
    c = ctx()
    s = fx.angle_add(c, a, b)
    d = fx.angle_sub(c, a, b)
    assert LO <= s <= HI and (s - (a + b)) % 2**32 == 0
    assert LO <= d <= HI and (d - (a - b)) % 2**32 == 0
    assert fx.angle_add(c, d, b) == a  # wrapping loses nothing
    assert c.saturations == 0


def test_angle_edge_conversions() -> None:
    assert fx.angle_from_float(math.pi / 2) == 2**30
    assert fx.angle_from_float(-math.pi) == LO
    assert fx.angle_from_float(math.pi) == LO  # +pi and -pi are one angle
    assert fx.angle_from_float(5 * math.pi / 2) == 2**30
    assert fx.angle_to_float(LO) == -math.pi


PI = Fraction("3.14159265358979323846264338327950288419716939937510582097494459")


@EXAMPLES
@given(words, st.integers(min_value=0, max_value=61))
def test_rad_to_angle(r: int, fr: int) -> None:
    c = ctx()
    got = fx.rad_to_angle(c, r, fr)
    # Exactly the documented formula with the Q1 constant ...
    assert got == fx.angle_wrap(half_up(Fraction(r * fx.RAD_TO_ANGLE_K, 2 ** (fr + 1))))
    # ... and within half an LSB plus the constant's error of the true value, modulo a turn.
    true = Fraction(r, 2**fr) * 2**31 / PI
    bound = Fraction(1, 2) + abs(Fraction(r, 2**fr)) * abs(Fraction(fx.RAD_TO_ANGLE_K, 2) - 2**31 / PI)
    diff = (got - true) % 2**32
    assert min(diff, 2**32 - diff) <= bound


@EXAMPLES
@given(words, st.integers(min_value=-2, max_value=60))
def test_angle_to_rad(a: int, fr: int) -> None:
    c = ctx()
    got = fx.angle_to_rad(c, a, fr)
    want, sat = clamp(half_up(Fraction(a * fx.PI_Q29, 2 ** (60 - fr))))
    assert got == want and c.saturations == sat
    if fr <= 29:
        assert sat == 0
    assert abs(fx.PI_Q29 - PI * 2**29) <= Fraction(1, 2)


# --- matrix primitives are the scalar primitives, element by element ----------------------------------


def _matrix(draw, rows: int, cols: int, bits: int) -> np.ndarray:  # type: ignore[no-untyped-def]
    lim = 2**bits
    vals = draw(st.lists(st.integers(min_value=-lim, max_value=lim - 1), min_size=rows * cols, max_size=rows * cols))
    return np.array(vals, dtype=np.int64).reshape(rows, cols)


@st.composite
def matmul_case(draw):  # type: ignore[no-untyped-def]
    rows = draw(st.integers(1, 5))
    inner = draw(st.integers(1, 5))
    cols = draw(st.integers(1, 5))
    bits = draw(st.sampled_from([8, 16, 24, 31]))
    s = draw(st.integers(0, 62))
    return _matrix(draw, rows, inner, 31), _matrix(draw, inner, cols, bits), s


@settings(max_examples=150, deadline=None, derandomize=True)
@given(matmul_case())
def test_matmul_is_dot_element_by_element(case) -> None:  # type: ignore[no-untyped-def]
    a, b, s = case
    cm, cs = ctx(), ctx()
    try:
        r = fx.matmul(cm, a, s, b, 0, 0)
    except fx.AccumulatorOverflowError:
        with pytest.raises(fx.AccumulatorOverflowError):
            for i in range(a.shape[0]):
                for j in range(b.shape[1]):
                    fx.dot(cs, a[i].tolist(), s, b[:, j].tolist(), 0, 0)
        return
    want = [[fx.dot(cs, a[i].tolist(), s, b[:, j].tolist(), 0, 0) for j in range(b.shape[1])]
            for i in range(a.shape[0])]
    assert r.tolist() == want
    assert cm.saturations == cs.saturations
    assert cm.counter.float_cycles == cs.counter.float_cycles  # the same MACs and narrowings


@settings(max_examples=100, deadline=None, derandomize=True)
@given(st.integers(1, 5), st.integers(1, 5), st.booleans(), st.integers(0, 62), st.data())
def test_matmul_bt_and_symmetric(n: int, inner: int, symmetric: bool, s: int, data) -> None:  # type: ignore[no-untyped-def]
    a = _matrix(data.draw, n, inner, 31)
    b = _matrix(data.draw, n, inner, data.draw(st.sampled_from([8, 16, 31])))
    cm, cs = ctx(), ctx()
    try:
        r = fx.matmul_bt(cm, a, s, b, 0, 0, symmetric=symmetric)
    except fx.AccumulatorOverflowError:
        return
    for i in range(n):
        for j in range(n):
            if symmetric and j < i:
                continue
            v = fx.dot(cs, a[i].tolist(), s, b[j].tolist(), 0, 0)
            assert r[i, j] == v
            if symmetric:
                assert r[j, i] == v
    assert cm.saturations == cs.saturations


@settings(max_examples=100, deadline=None, derandomize=True)
@given(st.integers(1, 5), st.integers(0, 62), st.booleans(), st.booleans(), st.data())
def test_outer_update_is_mul_then_sub(n: int, s: int, subtract: bool, symmetric: bool, data) -> None:  # type: ignore[no-untyped-def]
    p = _matrix(data.draw, n, n, 31)
    u = _matrix(data.draw, 1, n, 31)[0]
    v = _matrix(data.draw, 1, n, data.draw(st.sampled_from([8, 31])))[0]
    cm, cs = ctx(), ctx()
    r = fx.mat_add_outer(cm, p, u, s, v, 0, 0, subtract=subtract, symmetric=symmetric)
    op = fx.sub if subtract else fx.add
    for i in range(n):
        for j in range(n):
            if symmetric and j < i:
                assert r[i, j] == r[j, i]
                continue
            assert r[i, j] == op(cs, int(p[i, j]), fx.mul(cs, int(u[i]), s, int(v[j]), 0, 0))
    assert cm.saturations == cs.saturations


@settings(max_examples=100, deadline=None, derandomize=True)
@given(st.integers(1, 6), st.integers(1, 6), st.booleans(), st.data())
def test_elementwise_and_vector_ops(rows: int, cols: int, symmetric: bool, data) -> None:  # type: ignore[no-untyped-def]
    if symmetric:
        cols = rows
    a = _matrix(data.draw, rows, cols, 31)
    b = _matrix(data.draw, rows, cols, 31)
    k = data.draw(words)
    s = data.draw(st.integers(0, 62))
    cm, cs = ctx(), ctx()
    add = fx.mat_add(cm, a, b, symmetric=symmetric)
    sub = fx.mat_sub(cm, a, b, symmetric=symmetric)
    scaled = fx.vec_scale(cm, a[0], s, k, 0, 0)
    x = a[0][:cols] if cols <= a.shape[1] else a[0]
    mv = fx.matvec(cm, b, 31, x, 0, 31)
    for i in range(rows):
        for j in range(cols):
            if symmetric and j < i:
                assert add[i, j] == add[j, i] and sub[i, j] == sub[j, i]
                continue
            assert add[i, j] == fx.add(cs, int(a[i, j]), int(b[i, j]))
            assert sub[i, j] == fx.sub(cs, int(a[i, j]), int(b[i, j]))
    assert scaled.tolist() == [fx.mul(cs, int(v), s, k, 0, 0) for v in a[0]]
    assert mv.tolist() == [fx.dot(cs, b[i].tolist(), 31, x.tolist(), 0, 31) for i in range(rows)]
    assert cm.saturations == cs.saturations


def test_wrapping_int64_matmul_is_caught() -> None:
    # The broken variant the split accumulation exists to avoid: numpy's own int64 product.
    # It is exact while the true sum fits int64 (wrapping is modular), but when the sum does
    # not fit it returns a wrapped number that looks like any other.
    a = np.full((1, 12), HI, dtype=np.int64)
    b = np.full((12, 1), HI, dtype=np.int64)
    true_sum = 12 * HI * HI
    assert true_sum >= 2**63
    naive = int((a @ b)[0, 0])
    assert naive != true_sum and -(2**63) <= naive < 2**63  # silently wrong
    with pytest.raises(fx.AccumulatorOverflowError, match=rf"^matmul: 64-bit accumulator at \[0, 0\] = {true_sum} \(\+ rounding\) is outside int64"):
        fx.matmul(ctx(), a, 31, b, 0, 0)
    # Two such products fit (2 (2**31 - 1)**2 = 2**63 - 2**33 + 2, plus 2**30 rounding) and
    # are narrowed exactly: to 2**32 - 2, which saturates; three do not fit.
    assert fx.matmul(ctx(), a[:, :2], 31, b[:2, :], 0, 31).tolist() == [[HI]]
    assert clamp(half_up(Fraction(2 * HI * HI, 2**31))) == (HI, 1)
    with pytest.raises(fx.AccumulatorOverflowError):
        fx.matmul(ctx(), a[:, :3], 31, b[:3, :], 0, 31)


def test_matrix_errors_name_the_bad_element() -> None:
    c = ctx()
    with pytest.raises(fx.WordRangeError, match=re.escape("matmul: b[1, 0] = 2147483648 is not a 32-bit word")):
        fx.matmul(c, [[1, 2]], 0, [[1], [2**31]], 0, 0)
    with pytest.raises(fx.FixedTypeError, match=r"^matmul: a must be an integer array, not dtype float64"):
        fx.matmul(c, [[1.5]], 0, [[1]], 0, 0)
    with pytest.raises(fx.FixedShapeError, match=r"^matmul: shapes \(1, 2\) and \(3, 1\) do not chain"):
        fx.matmul(c, [[1, 2]], 0, [[1], [2], [3]], 0, 0)
    with pytest.raises(ValueError):
        fx.matmul_bt(c, [[1, 2]], 0, [[1, 2], [3, 4]], 0, 0, symmetric=True)


# --- argument checking and the context -----------------------------------------------------------------


def test_scalar_argument_errors() -> None:
    c = ctx()
    with pytest.raises(fx.WordRangeError, match=r"^add: b = 2147483648 is not a 32-bit word \(allowed -2147483648\.\.2147483647\)$"):
        fx.add(c, 1, 2**31)
    with pytest.raises(fx.FixedTypeError, match=r"^mul: a must be an integer word, not 1\.5$"):
        fx.mul(c, 1.5, 0, 1, 0, 0)  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        fx.sin(c, "0")  # type: ignore[arg-type]
    assert fx.add(c, np.int64(5), np.int32(7)) == 12  # type: ignore[arg-type]  # numpy integers are converted
    assert type(fx.add(c, np.int64(5), 7)) is int  # type: ignore[arg-type]
    assert c.counter.cycles == 3 + 3  # failed calls charge nothing


def test_counter_estimates_and_snapshots() -> None:
    counter = fx.CycleCounter()
    c = fx.FixedContext(counter)
    before = counter.snapshot()
    fx.add(c, 1, 2)
    fx.mul(c, 3, 0, 4, 0, 0)
    fx.div(c, 1, 0, 3, 0, 30)
    counter.charge(100)
    delta = counter.snapshot() - before
    assert delta.float_cycles == 182 + 144 + 799 + 100
    assert delta.double_cycles == 231 + 224 + 1557 + 100
    assert delta.cycles == counter.cycles and counter.other_cycles == 100
    with pytest.raises(fx.FixedTypeError):
        counter.charge(1.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^cycles must be >= 0, not -1$"):
        counter.charge(-1)
    counter.reset()
    assert counter.cycles == 0 and counter.float_cycles == 0

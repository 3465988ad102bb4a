"""Benchmark: Python time of the fixed-point primitives, above all the 12-state covariance
propagation P' = F P F^T + Q in scaled Q1.30, against the same in float64 numpy.

Run: ``python benchmarks/bench_fixedpoint.py [--repeat N]``. Prints microseconds per call,
the ratio to float64, and the modelled ARM7TDMI cycles of one propagation (and what they
are at 60 MHz), with the software-float estimates beside them.

Wall-clock figures depend on the machine; the cycle counts do not.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from firmware_model import fixedpoint as fx  # noqa: E402

STATES = 12
Q_F = 24  # the scaled transition F~ in Q7.24


def _problem(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A 12-state transition near I + A dt and a well-conditioned scaled covariance."""
    rng = np.random.default_rng(seed)
    f = np.eye(STATES) + 0.05 * rng.standard_normal((STATES, STATES))
    root = rng.standard_normal((STATES, STATES))
    p = root @ root.T
    p = 0.8 * p / np.max(np.diag(p))  # scaled so every p_ii < 1: headroom below 2
    q = 1e-4 * np.eye(STATES)
    return (fx.matrix_to_fixed(f, Q_F), fx.matrix_to_fixed(p, fx.Q_COV), fx.matrix_to_fixed(q, fx.Q_COV), f, p, q)


def propagate(ctx: fx.FixedContext, f: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """p' = F~ p F~^T + q: two products and a symmetric add, the result exactly symmetric."""
    fp = fx.matmul(ctx, f, Q_F, p, fx.Q_COV, fx.Q_COV)
    fpft = fx.matmul_bt(ctx, fp, fx.Q_COV, f, Q_F, fx.Q_COV, symmetric=True)
    return fx.mat_add(ctx, fpft, q, symmetric=True)


def _time(fn: Callable[[], object], repeat: int) -> float:
    """Best of five runs of ``repeat`` calls, seconds per call."""
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(repeat):
            fn()
        best = min(best, (time.perf_counter() - t0) / repeat)
    return best


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=500, help="calls per timing run (default 500)")
    args = parser.parse_args(argv)
    f, p, q, ff, pf, qf = _problem(seed=20240611)
    ctx = fx.FixedContext()

    t_fixed = _time(lambda: propagate(ctx, f, p, q), args.repeat)
    t_float = _time(lambda: ff @ pf @ ff.T + qf, args.repeat)

    one = fx.FixedContext()
    result = propagate(one, f, p, q)
    # The float64 reference on the very words the fixed-point code saw: what is left is
    # the fixed point's own rounding (two narrowings), not the quantisation of the inputs.
    fw, pw, qw = (fx.matrix_to_float(m, k) for m, k in ((f, Q_F), (p, fx.Q_COV), (q, fx.Q_COV)))
    err = float(np.max(np.abs(fx.matrix_to_float(result, fx.Q_COV) - (fw @ pw @ fw.T + qw))))
    c = one.counter
    print("12x12 scaled-covariance propagation P' = F P F^T + Q (fixed point, Q1.30):")
    print(f"  python time        {t_fixed * 1e6:9.1f} us per propagation")
    print(f"  float64 numpy      {t_float * 1e6:9.1f} us per propagation  (fixed / float = {t_fixed / t_float:.1f}x)")
    print(f"  ARM7TDMI cycles    {c.cycles:9d}  = {c.cycles / 60.0:8.1f} us at 60 MHz")
    print(f"  soft float (est.)  {c.float_cycles:9d}  = {c.float_cycles / 60.0:8.1f} us   ({c.float_cycles / c.cycles:.1f}x)")
    print(f"  soft double (est.) {c.double_cycles:9d}  = {c.double_cycles / 60.0:8.1f} us   ({c.double_cycles / c.cycles:.1f}x)")
    print(f"  saturations {one.saturations}, max |fixed - float of the same words| = {err:.2e}"
          f" (LSB {2.0 ** -30:.1e}), symmetric: {bool(np.array_equal(result, result.T))}")

    print("scalar primitives (python time per call):")
    cases: list[tuple[str, Callable[[], object]]] = [
        ("add", lambda: fx.add(ctx, 123456789, -987654321)),
        ("mul Q24 x Q30 -> Q24", lambda: fx.mul(ctx, 123456789, 24, -987654, 30, 24)),
        ("div Q30 / Q30 -> Q30", lambda: fx.div(ctx, 12345678, 30, 987654321, 30, 30)),
        ("recip Q30 -> Q30", lambda: fx.recip(ctx, 987654321, 30, 30)),
        ("sqrt Q30 -> Q30", lambda: fx.sqrt(ctx, 123456789, 30, 30)),
        ("sincos", lambda: fx.sincos(ctx, 123456789)),
        ("atan2", lambda: fx.atan2(ctx, 12345, -67890)),
        ("dot 12", lambda: fx.dot(ctx, p[0].tolist(), 30, p[1].tolist(), 30, 30)),
    ]
    for name, fn in cases:
        print(f"  {name:24s} {_time(fn, args.repeat * 4) * 1e6:7.2f} us")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

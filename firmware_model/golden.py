"""Golden vectors: the integer inputs and outputs of fixed-point primitive calls, as text.

A :class:`~firmware_model.fixedpoint.FixedContext` made with ``record=True`` logs every
primitive call; :func:`records` turns the log into :class:`Record` values, :func:`dumps`
writes them in the format below, :func:`loads` reads it back and :func:`replay` calls each
primitive again on a fresh context and reports every difference in result, cycles or
saturations. A committed file that replays with no mismatch pins the arithmetic, its
rounding and its cycle model bit for bit.

File format (UTF-8 text, one call per line; docs/fixedpoint.md has the same)::

    # comment lines and blank lines are ignored
    insfil-fixedpoint-golden 1
    mul a=123456789 fa=24 b=-987654 fb=30 fr=24 -> result=-113559 cycles=13 saturations=0
    matmul a=[[1,2],[3,4]] fa=30 b=[[5,6],[7,8]] fb=30 fr=30 -> result=[[0,0],[0,0]] cycles=219 saturations=0

* The first non-comment line is the header ``insfil-fixedpoint-golden 1`` (format version 1).
* A record is the primitive's name, its arguments after the context as ``name=value`` in
  signature order, the token ``->``, then ``result=``, ``cycles=`` and ``saturations=``
  (the cycles charged and saturations counted by that one call).
* A value has no spaces: a decimal integer, ``true``/``false``, or a JSON list of them
  (a vector ``[1,-2]``, a matrix ``[[1,2],[3,4]]``; ``sincos`` returns ``[sin,cos]``).

Command line: ``python -m firmware_model.golden write PATH`` writes the standard sequence
(:func:`standard_sequence`); ``python -m firmware_model.golden check PATH`` replays a file.
"""

from __future__ import annotations

import inspect
import json
import sys
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, Union

import numpy as np

from firmware_model import fixedpoint as fx
from firmware_model.fixedpoint import FixedContext, GoldenError

HEADER: Final = "insfil-fixedpoint-golden 1"

#: A value in a record: an int, a bool, or nested lists of them.
Value = Union[int, bool, list["Value"]]

#: The primitives a golden file may name.
PRIMITIVES: Final[dict[str, Callable[..., Any]]] = {
    name: getattr(fx, name)
    for name in (
        "add", "sub", "neg", "absolute", "convert", "mul", "mac", "narrow", "dot", "div", "recip",
        "sqrt", "sin", "cos", "sincos", "atan2", "angle_add", "angle_sub", "rad_to_angle",
        "angle_to_rad", "matmul", "matmul_bt", "matvec", "mat_add", "mat_sub", "mat_add_outer",
        "vec_scale",
    )
}


def _param_names(fn: Callable[..., Any]) -> tuple[str, ...]:
    params = list(inspect.signature(fn).parameters)
    return tuple(params[1:])  # without ctx


_PARAMS: Final[dict[str, tuple[str, ...]]] = {name: _param_names(fn) for name, fn in PRIMITIVES.items()}
_KEYWORD_ONLY: Final[dict[str, frozenset[str]]] = {
    name: frozenset(p.name for p in inspect.signature(fn).parameters.values() if p.kind is p.KEYWORD_ONLY)
    for name, fn in PRIMITIVES.items()
}


def canonical(value: Any) -> Value:
    """A primitive's argument or result as plain ints, bools and lists (arrays, tuples)."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, np.ndarray):
        return canonical(value.tolist())
    if isinstance(value, (list, tuple)):
        return [canonical(v) for v in value]
    raise GoldenError(f"cannot write {value!r} ({type(value).__name__}) into a golden record")


@dataclass(frozen=True)
class Record:
    """One primitive call: name, arguments (after ctx, signature order), result, cycles
    charged and saturations counted by the call."""

    op: str
    args: tuple[Value, ...]
    result: Value
    cycles: int
    saturations: int


@dataclass(frozen=True)
class Mismatch:
    """A replayed record that came out differently: which record (0-based index and its
    line in the file, 0 if not from a file), which field, expected and got."""

    index: int
    line: int
    op: str
    field: str
    expected: object
    got: object

    def __str__(self) -> str:
        return (f"record {self.index} (line {self.line}) {self.op}: {self.field} "
                f"expected {self.expected!r}, got {self.got!r}")


def records(ctx: FixedContext) -> list[Record]:
    """The calls logged by a recording context, as records."""
    if ctx.log is None:
        raise GoldenError("the context is not recording: make it with FixedContext(record=True)")
    return [Record(op, tuple(canonical(a) for a in args), canonical(result), cyc, sat)
            for op, args, result, cyc, sat in ctx.log]


def _dump_value(v: Value) -> str:
    return json.dumps(v, separators=(",", ":"))


def dumps(recs: Iterable[Record], comment: str = "") -> str:
    """The golden text of ``recs``, with ``comment`` lines (if any) at the top."""
    lines = [f"# {line}".rstrip() for line in comment.splitlines()]
    lines.append(HEADER)
    for r in recs:
        names = _PARAMS.get(r.op)
        if names is None:
            raise GoldenError(f"unknown primitive {r.op!r} (allowed: {', '.join(sorted(PRIMITIVES))})")
        if len(names) != len(r.args):
            raise GoldenError(f"{r.op}: {len(r.args)} arguments for parameters {names}")
        args = " ".join(f"{n}={_dump_value(a)}" for n, a in zip(names, r.args))
        lines.append(f"{r.op} {args} -> result={_dump_value(r.result)} cycles={r.cycles} "
                     f"saturations={r.saturations}")
    return "\n".join(lines) + "\n"


def dump(recs: Iterable[Record], path: str | Path, comment: str = "") -> None:
    """Write :func:`dumps` to ``path``."""
    Path(path).write_text(dumps(recs, comment), encoding="utf-8")


def _parse_value(token: str, lineno: int, what: str) -> Value:
    try:
        v = json.loads(token)
    except json.JSONDecodeError as exc:
        raise GoldenError(f"line {lineno}: {what} value {token!r} is not an integer or list ({exc.msg})") from None

    def check(x: object) -> Value:
        if isinstance(x, bool) or isinstance(x, int):
            return x
        if isinstance(x, list):
            return [check(y) for y in x]
        raise GoldenError(f"line {lineno}: {what} value {token!r} holds {x!r}; only integers, "
                          "true/false and lists are allowed")

    return check(v)


def _field(token: str, lineno: int) -> tuple[str, str]:
    name, sep, value = token.partition("=")
    if not sep or not name or not value:
        raise GoldenError(f"line {lineno}: expected name=value, got {token!r}")
    return name, value


def _parse_line(line: str, lineno: int) -> Record:
    tokens = line.split()
    op = tokens[0]
    names = _PARAMS.get(op)
    if names is None:
        raise GoldenError(f"line {lineno}: unknown primitive {op!r} (allowed: {', '.join(sorted(PRIMITIVES))})")
    if "->" not in tokens:
        raise GoldenError(f"line {lineno}: no '->' between arguments and result in {line!r}")
    arrow = tokens.index("->")
    arg_tokens = tokens[1:arrow]
    out_tokens = tokens[arrow + 1:]
    if len(arg_tokens) != len(names):
        raise GoldenError(f"line {lineno}: {op} takes {len(names)} arguments {names}, got {len(arg_tokens)}")
    args = []
    for expected, token in zip(names, arg_tokens):
        name, value = _field(token, lineno)
        if name != expected:
            raise GoldenError(f"line {lineno}: {op} argument {name!r} where {expected!r} was expected")
        args.append(_parse_value(value, lineno, name))
    outs = [_field(t, lineno) for t in out_tokens]
    if [n for n, _ in outs] != ["result", "cycles", "saturations"]:
        raise GoldenError(f"line {lineno}: after '->' expected result=, cycles=, saturations=, got "
                          f"{' '.join(out_tokens)!r}")
    result = _parse_value(outs[0][1], lineno, "result")
    counts = []
    for name, value in outs[1:]:
        v = _parse_value(value, lineno, name)
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise GoldenError(f"line {lineno}: {name} must be an integer >= 0, not {value!r}")
        counts.append(v)
    return Record(op, tuple(args), result, counts[0], counts[1])


def loads_with_lines(text: str) -> list[tuple[int, Record]]:
    """Parse golden text: (line number, record) pairs. Raises :class:`GoldenError`."""
    out: list[tuple[int, Record]] = []
    header_seen = False
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if not header_seen:
            if line != HEADER:
                raise GoldenError(f"line {lineno}: expected the header {HEADER!r}, got {line!r}")
            header_seen = True
            continue
        out.append((lineno, _parse_line(line, lineno)))
    if not header_seen:
        raise GoldenError(f"no header {HEADER!r}: not a golden-vector file")
    return out


def loads(text: str) -> list[Record]:
    """Parse golden text into records. Raises :class:`GoldenError`."""
    return [r for _, r in loads_with_lines(text)]


def load(path: str | Path) -> list[Record]:
    """Parse a golden file into records."""
    return loads(Path(path).read_text(encoding="utf-8"))


def _call(rec: Record) -> tuple[Value, int, int]:
    fn = PRIMITIVES[rec.op]
    names = _PARAMS[rec.op]
    kw_only = _KEYWORD_ONLY[rec.op]
    positional = [a for n, a in zip(names, rec.args) if n not in kw_only]
    keywords = {n: a for n, a in zip(names, rec.args) if n in kw_only}
    ctx = FixedContext()
    result = fn(ctx, *positional, **keywords)
    return canonical(result), ctx.counter.cycles, ctx.saturations


def replay(recs: Sequence[Record] | Sequence[tuple[int, Record]]) -> list[Mismatch]:
    """Call every record's primitive again, each on a fresh context; list the differences.

    Accepts records or (line, record) pairs from :func:`loads_with_lines`. A primitive that
    now raises a fixed-point error is reported as a mismatch of field ``error``.
    """
    out: list[Mismatch] = []
    for index, item in enumerate(recs):
        line, rec = item if isinstance(item, tuple) else (0, item)
        if rec.op not in PRIMITIVES:
            out.append(Mismatch(index, line, rec.op, "op", sorted(PRIMITIVES), rec.op))
            continue
        try:
            result, cycles, sats = _call(rec)
        except fx.FixedPointError as exc:
            out.append(Mismatch(index, line, rec.op, "error", None, f"{type(exc).__name__}: {exc}"))
            continue
        for field, expected, got in (("result", rec.result, result), ("cycles", rec.cycles, cycles),
                                     ("saturations", rec.saturations, sats)):
            if expected != got:
                out.append(Mismatch(index, line, rec.op, field, expected, got))
    return out


def replay_file(path: str | Path) -> list[Mismatch]:
    """:func:`replay` of a golden file, mismatches carrying their line numbers."""
    return replay(loads_with_lines(Path(path).read_text(encoding="utf-8")))


def standard_sequence(ctx: FixedContext, seed: int = 20240611) -> None:
    """Run a representative sequence of every primitive on ``ctx`` (seeded, deterministic):
    typical EKF-sized values, the rounding ties, and each saturation and wrap boundary."""
    rng = np.random.default_rng(seed)

    def words(n: int, bits: int = 31) -> list[int]:
        return [int(v) for v in rng.integers(-(1 << bits), 1 << bits, n)]

    lo, hi = fx.WORD_MIN, fx.WORD_MAX
    for a, b in ((1, 2), (hi, 1), (lo, -1), *zip(words(4), words(4))):
        fx.add(ctx, a, b)
        fx.sub(ctx, a, b)
    for a in (0, 1, -1, lo, hi, *words(2)):
        fx.neg(ctx, a)
        fx.absolute(ctx, a)
    for a, f_from, f_to in ((3, 1, 0), (-3, 1, 0), (5, 2, 0), (hi, 0, 1), (lo, 10, 12), (12345, 16, 24),
                            (words(1)[0], 30, 16), (-7, 3, 1), (lo, 32, 0), (1, 0, 31)):
        fx.convert(ctx, a, f_from, f_to)
    for a, fa, b, fb, fr in ((3, 1, 1, 0, 0), (-3, 1, 1, 0, 0), (lo, 31, lo, 31, 31), (lo, 31, lo, 31, 32),
                             (fx.to_fixed(9.81, 26), 26, fx.to_fixed(0.1, 28), 28, 24), (hi, 0, hi, 0, 0),
                             (200, 0, 255, 0, 0), (200, 0, 65535, 0, 0), (200, 0, 1 << 20, 0, 0),
                             *((a, 30, b, 30, 30) for a, b in zip(words(4), words(4))),
                             (words(1)[0], 24, words(1)[0], 30, 0), (words(1)[0], 24, words(1)[0], 30, 40)):
        fx.mul(ctx, a, fa, b, fb, fr)
    acc = 0
    for a, b in zip(words(3), words(3)):
        acc = fx.mac(ctx, acc, a, b)
    fx.narrow(ctx, acc, 31)
    fx.narrow(ctx, (1 << 62) + (1 << 61), 30)
    fx.dot(ctx, words(12), 30, words(12), 24, 30)
    fx.dot(ctx, [hi, hi], 30, [hi, hi], 30, 31)  # 2**63 - 2**33 + 2: fits, then saturates
    for n, fn, d, fd, fr in ((1, 0, 3, 0, 30), (-1, 0, 3, 0, 30), (1, 0, 2, 0, 0), (-1, 0, 2, 0, 0),
                             (3, 0, 2, 0, 0), (hi, 0, 1, 0, 1), (lo, 0, -1, 0, 0),
                             (fx.to_fixed(0.5, 24), 24, fx.to_fixed(12.5, 24), 24, 30),
                             *((a, 30, b, 30, 30) for a, b in zip(words(3), words(3)))):
        fx.div(ctx, n, fn, d, fd, fr)
    for d, fd, fr in ((fx.to_fixed(4.0, 24), 24, 30), (fx.to_fixed(-0.001, 30), 30, 16), (1, 30, 30)):
        fx.recip(ctx, d, fd, fr)
    for x, fx_, fr in ((fx.to_fixed(1.5, 30), 30, 30), (0, 30, 30), (-5, 30, 30), (hi, 0, 16), (1, 30, 30)):
        fx.sqrt(ctx, x, fx_, fr)
    for a in (0, 1 << 30, lo, hi, (1 << 29) + 12345, *words(4)):
        fx.sin(ctx, a)
        fx.cos(ctx, a)
        fx.sincos(ctx, a)
    for y, x in ((0, 0), (0, 1), (1, 0), (0, -5), (-3, -3), (lo, lo), (hi, lo), *zip(words(4), words(4))):
        fx.atan2(ctx, y, x)
    for a, b in ((hi, 1), (lo, -1), (1 << 30, 1 << 30), *zip(words(2), words(2))):
        fx.angle_add(ctx, a, b)
        fx.angle_sub(ctx, a, b)
    for r, fr in ((fx.to_fixed(3.14159, 29), 29), (fx.to_fixed(-1.0, 29), 29), (hi, 0), (12345, 40)):
        fx.rad_to_angle(ctx, r, fr)
    for a, fr in ((1 << 30, 29), (lo, 29), (hi, 30), (words(1)[0], 16)):
        fx.angle_to_rad(ctx, a, fr)
    a4 = np.array([words(4, 30) for _ in range(4)], dtype=np.int64)
    b4 = np.array([words(4, 30) for _ in range(4)], dtype=np.int64)
    fx.matmul(ctx, a4, 31, b4, 31, 31)
    f6 = np.array([words(6, 24) for _ in range(6)], dtype=np.int64) + (np.eye(6, dtype=np.int64) << 24)
    p6 = np.array([words(6, 29) for _ in range(6)], dtype=np.int64)
    p6 = (p6 + p6.T) // 2
    fp = fx.matmul(ctx, f6, 24, p6, 30, 30)
    fx.matmul_bt(ctx, fp, 30, f6, 24, 30, symmetric=True)
    fx.matmul_bt(ctx, a4, 31, b4, 31, 31)
    fx.matvec(ctx, f6, 24, np.array(words(6, 28)), 30, 30)
    fx.mat_add(ctx, p6, p6 << 1, symmetric=True)
    fx.mat_sub(ctx, a4, -b4)
    u = np.array(words(6, 30), dtype=np.int64)
    fx.mat_add_outer(ctx, p6, u, 30, u, 30, 30, symmetric=True)
    fx.mat_add_outer(ctx, a4, u[:4], 30, u[2:], 30, 30, subtract=False)
    fx.vec_scale(ctx, u, 30, fx.to_fixed(-0.75, 30), 30, 30)


def main(argv: list[str] | None = None) -> int:
    """``write PATH`` or ``check PATH``; exit 0 on success, 1 on mismatches, 2 on bad usage."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2 or args[0] not in ("write", "check"):
        print("usage: python -m firmware_model.golden {write|check} PATH", file=sys.stderr)
        return 2
    path = Path(args[1])
    if args[0] == "write":
        ctx = FixedContext(record=True)
        standard_sequence(ctx)
        dump(records(ctx), path, comment=(
            "Golden vectors of firmware_model.fixedpoint: standard_sequence(seed=20240611).\n"
            "Regenerate only on a deliberate change of the arithmetic or its cycle model:\n"
            "python -m firmware_model.golden write tests/data/golden/fixedpoint_v1.golden"))
        print(f"wrote {len(ctx.log or [])} records to {path}")
        return 0
    try:
        mismatches = replay_file(path)
    except (OSError, GoldenError) as exc:
        print(f"{path}: {exc}", file=sys.stderr)
        return 2
    for m in mismatches:
        print(f"{path}: {m}")
    return 1 if mismatches else 0


if __name__ == "__main__":
    raise SystemExit(main())

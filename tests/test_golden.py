"""Golden vectors: the committed file replays bit for bit; broken arithmetic does not."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from firmware_model import arm7_costs as costs
from firmware_model import fixedpoint as fx
from firmware_model import golden

GOLDEN = Path(__file__).resolve().parent / "data" / "golden" / "fixedpoint_v1.golden"


def test_committed_golden_file_replays_bit_for_bit() -> None:
    pairs = golden.loads_with_lines(GOLDEN.read_text(encoding="utf-8"))
    assert len(pairs) > 100
    assert {r.op for _, r in pairs} == set(golden.PRIMITIVES)  # every primitive is pinned
    assert any(r.saturations for _, r in pairs)
    assert golden.replay(pairs) == []


def test_committed_file_is_the_standard_sequence() -> None:
    # Regeneration is deterministic: the file is exactly what the code writes today.
    ctx = fx.FixedContext(record=True)
    golden.standard_sequence(ctx)
    assert golden.records(ctx) == golden.load(GOLDEN)


def test_round_trip_of_a_recorded_sequence(tmp_path: Path) -> None:
    ctx = fx.FixedContext(record=True)
    v = fx.mul(ctx, fx.to_fixed(12.5, fx.Q_SPEED), fx.Q_SPEED, fx.to_fixed(0.5, fx.Q_UNIT), fx.Q_UNIT, fx.Q_SPEED)
    s, c = fx.sincos(ctx, fx.angle_from_float(0.3))
    fx.dot(ctx, [v, s], fx.Q_SPEED, [c, c], fx.Q_UNIT, fx.Q_SPEED)
    p = fx.matmul_bt(ctx, np.array([[1 << 30, 5], [7, 1 << 29]]), 30, np.eye(2, dtype=np.int64) << 30, 30, 30,
                     symmetric=True)
    fx.mat_add_outer(ctx, p, [1 << 20, -(1 << 20)], 30, [3, 4], 30, 30, symmetric=True)
    recs = golden.records(ctx)
    assert len(recs) == 5
    assert recs[1] == golden.Record("sincos", (fx.angle_from_float(0.3),), [s, c], recs[1].cycles, 0)
    path = tmp_path / "run.golden"
    golden.dump(recs, path, comment="a test\nsecond line")
    text = path.read_text(encoding="utf-8")
    assert text.startswith("# a test\n# second line\ninsfil-fixedpoint-golden 1\nmul a=209715200 fa=24 b=536870912 ")
    assert golden.load(path) == recs
    assert golden.replay_file(path) == []
    assert recs == golden.records(ctx)  # the log is not consumed
    assert ctx.counter.cycles == sum(r.cycles for r in recs)


def _truncating_mul(ctx: fx.FixedContext, a: int, fa: int, b: int, fb: int, fr: int) -> int:
    s = fa + fb - fr
    r = (a * b) >> s  # truncation instead of round to nearest
    r = max(fx.WORD_MIN, min(fx.WORD_MAX, r))
    ctx.counter.cycles += 2 + costs.narrow_cycles(s) + costs.mul_m(b)
    return r


def test_replay_catches_a_truncating_multiply(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(golden.PRIMITIVES, "mul", _truncating_mul)
    mismatches = golden.replay_file(GOLDEN)
    assert mismatches, "a truncating mul replayed clean: the golden file pins nothing"
    assert {m.op for m in mismatches} == {"mul"}
    assert {m.field for m in mismatches} <= {"result", "saturations"}
    first = mismatches[0]
    assert re.fullmatch(r"record \d+ \(line \d+\) mul: (result|saturations) expected -?\d+, got -?\d+", str(first))


def test_replay_catches_a_changed_cycle_model(monkeypatch: pytest.MonkeyPatch) -> None:
    # SIN one cycle cheaper (say, forgetting the LDR of the table base is 3 cycles, not 2).
    monkeypatch.setattr(costs, "SIN", costs.SIN - 1)  # the module fixedpoint reads
    mismatches = golden.replay_file(GOLDEN)
    assert {(m.op, m.field) for m in mismatches} == {("sin", "cycles"), ("sincos", "cycles")}


def test_replay_reports_a_primitive_that_now_raises() -> None:
    rec = golden.Record("div", (1, 0, 0, 0, 0), 0, 0, 0)
    (m,) = golden.replay([rec])
    assert m.field == "error" and m.got == "FixedZeroDivisionError: div: division of 1 by zero"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("mul a=1 fa=0 b=1 fb=0 fr=0 -> result=1 cycles=6 saturations=0\n",
         r"^line 1: expected the header 'insfil-fixedpoint-golden 1', got 'mul a=1"),
        ("# only a comment\n", r"^no header 'insfil-fixedpoint-golden 1': not a golden-vector file$"),
        ("insfil-fixedpoint-golden 1\nfma a=1 -> result=1 cycles=1 saturations=0\n",
         r"^line 2: unknown primitive 'fma' \(allowed: absolute, add, "),
        ("insfil-fixedpoint-golden 1\nadd a=1 c=2 -> result=3 cycles=3 saturations=0\n",
         r"^line 2: add argument 'c' where 'b' was expected$"),
        ("insfil-fixedpoint-golden 1\nadd a=1 b=2 result=3 cycles=3 saturations=0\n",
         r"^line 2: no '->' between arguments and result"),
        ("insfil-fixedpoint-golden 1\nadd a=1 b=2.5 -> result=3 cycles=3 saturations=0\n",
         r"^line 2: b value '2\.5' holds 2\.5; only integers, true/false and lists are allowed$"),
        ("insfil-fixedpoint-golden 1\n\nadd a=1 b=x -> result=3 cycles=3 saturations=0\n",
         r"^line 3: b value 'x' is not an integer or list"),
        ("insfil-fixedpoint-golden 1\nadd a=1 b=2 -> result=3 saturations=0 cycles=3\n",
         r"^line 2: after '->' expected result=, cycles=, saturations=, got 'result=3 saturations=0 cycles=3'$"),
        ("insfil-fixedpoint-golden 1\nadd a=1 b=2 -> result=3 cycles=-3 saturations=0\n",
         r"^line 2: cycles must be an integer >= 0, not '-3'$"),
        ("insfil-fixedpoint-golden 1\nadd a=1 -> result=3 cycles=3 saturations=0\n",
         r"^line 2: add takes 2 arguments \('a', 'b'\), got 1$"),
    ],
)
def test_malformed_files_are_rejected_with_their_line(text: str, message: str) -> None:
    with pytest.raises(fx.GoldenError, match=message):
        golden.loads(text)
    with pytest.raises(ValueError):
        golden.loads(text)


def test_records_need_a_recording_context() -> None:
    with pytest.raises(fx.GoldenError, match=r"^the context is not recording"):
        golden.records(fx.FixedContext())


def test_command_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "g.golden"
    assert golden.main(["write", str(out)]) == 0
    assert out.read_text(encoding="utf-8") == GOLDEN.read_text(encoding="utf-8")
    assert golden.main(["check", str(out)]) == 0
    bad = tmp_path / "bad.golden"
    bad.write_text("insfil-fixedpoint-golden 1\nadd a=1 b=2 -> result=4 cycles=3 saturations=0\n", encoding="utf-8")
    assert golden.main(["check", str(bad)]) == 1
    assert "record 0 (line 2) add: result expected 4, got 3" in capsys.readouterr().out
    assert golden.main(["frobnicate"]) == 2


def _fenced_example(text: str, after: str) -> str:
    start = text.index("```", text.index(after)) + 3
    return text[text.index("\n", start) + 1:text.index("```", start)]


def test_documented_examples_replay() -> None:
    # The format examples in docs/fixedpoint.md and golden's docstring are real records.
    doc = (Path(__file__).resolve().parent.parent / "docs" / "fixedpoint.md").read_text(encoding="utf-8")
    assert golden.replay(golden.loads_with_lines(_fenced_example(doc, "Format, version 1"))) == []
    assert golden.__doc__ is not None
    block = golden.__doc__.split("::", 1)[1].split("\n\n")[1]
    recs = golden.loads("\n".join(line[4:] for line in block.splitlines()))
    assert len(recs) == 2 and golden.replay(recs) == []

"""The ARM7 core's compiled cycle hooks (emulator/hw/arm7/_hooks.c) against the Python ones.

The Python hooks are the reference (test_arm7_core.py and test_lpc23xx.py run on both
through ``conftest.arm7_backend``). Here both run side by side on arbitrary programs of
conditional data processing, multiplies (whose cost depends on Rs) and forward branches,
with arbitrary register values, flash wait states, budgets and precise stops: every
stop's cycle count, instruction count and registers must be equal. Then whole runs of the
bundled navigation firmware, summary.json and every series byte for byte, against
``INSFIL_PURE=1`` in a child process.
"""

from __future__ import annotations

import os

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from emulator.hw.arm7 import core as core_mod
from emulator.hw.arm7.core import Arm7Core
from emulator.hw.arm7.errors import Arm7Fault
from run_support import assert_compiled_and_pure_runs_agree

needs_hooks = pytest.mark.skipif(not core_mod.compiled_hooks_available(),
                                 reason="the compiled ARM7 hooks are not built (INSFIL_PURE set, or no C compiler)")

B_SELF = 0xEAFFFFFE          # b .
# register values: the multiplier's early termination tells small, small negative and wide apart
OPERANDS = st.one_of(st.integers(0, 0xFF), st.integers(0xFFFFFF00, 0xFFFFFFFF), st.integers(0, 0xFFFFFF),
                     st.integers(0xFF000000, 0xFFFFFFFF), st.integers(0, 0xFFFFFFFF))


@st.composite
def arm_words(draw, n_max: int = 40) -> list[int]:
    """ARMv4 words: data processing (register or immediate operand, any condition, S or
    not), MUL/MLA/UMULL/SMULL (early termination on Rs), forward branches inside the
    program; registers r0..r7 only, so the PC is never written but by the branches; the
    whole run 1..12 times by a loop on r9."""
    n = draw(st.integers(1, n_max))
    out = []
    for i in range(n):
        cond = draw(st.sampled_from([0xE] * 4 + list(range(15))))
        kind = draw(st.sampled_from(["dp", "dp", "dp", "mul", "mull", "b"]))
        rd, rn, rm, rs = (draw(st.integers(0, 7)) for _ in range(4))
        if kind == "dp":
            opcode = draw(st.integers(0, 15))
            s = 1 if opcode in (8, 9, 10, 11) else draw(st.integers(0, 1))   # TST..CMN need S
            if draw(st.booleans()):
                op2 = (1 << 25) | (draw(st.integers(0, 15)) << 8) | draw(st.integers(0, 255))
            else:
                op2 = (draw(st.integers(0, 3)) << 5) | (draw(st.integers(0, 31)) << 7) | rm
            out.append((cond << 28) | (opcode << 21) | (s << 20) | (rn << 16) | (rd << 12) | op2)
        elif kind == "mul":
            acc = draw(st.integers(0, 1))
            if rd == rm:
                rd = (rm + 1) & 7
            out.append((cond << 28) | (acc << 21) | (draw(st.integers(0, 1)) << 20) | (rd << 16) | (rn << 12)
                       | (rs << 8) | 0x90 | rm)
        elif kind == "mull":
            signed, acc = draw(st.integers(0, 1)), draw(st.integers(0, 1))
            hi, lo = rd, (rd + 1) & 7
            if rm in (hi, lo):
                rm = (lo + 1) & 7
            out.append((cond << 28) | (1 << 23) | (signed << 22) | (acc << 21) | (draw(st.integers(0, 1)) << 20)
                       | (hi << 16) | (lo << 12) | (rs << 8) | 0x90 | rm)
        else:
            ahead = draw(st.integers(0, max(0, n - i - 1)))    # to an instruction of the program or the b .
            out.append((cond << 28) | (0xA << 24) | ((ahead - 1) & 0xFFFFFF))
    # a loop around it (r9 counts, the body never touches it), so that blocks run again
    # and the C hook costs them from its table (a block's first run is the Python hook's)
    k = draw(st.integers(1, 12))
    return [0xE3A09000 | k, *out, 0xE2599001, 0x1A000000 | ((-(n + 3)) & 0xFFFFFF), B_SELF]


def _observe(compiled: bool, words: list[int], regs: list[int], ws: tuple[int, int], budgets: list[int],
             precise: bool) -> list:
    core = Arm7Core(compiled=compiled, precise_stops=precise)
    assert core.compiled is compiled
    core.map_flash(0, 0x10000, b"".join(w.to_bytes(4, "little") for w in words))
    core.map_ram(0x40000000, 0x8000)
    core.set_flash_wait(*ws)
    core.reset()
    for n, v in enumerate(regs):
        core.set_reg(n, v)
    seen: list = []
    try:
        for b in budgets:
            core.run(core.cycles + b)
            seen.append((core.cycles, core.instructions, core.pc, core.cpsr, [core.reg(n) for n in range(8)]))
    except Arm7Fault as e:          # (Unicorn refuses some encodings the decoder lets through)
        seen.append(("fault", type(e).__name__, str(e), core.cycles, core.instructions))
    return seen


@needs_hooks
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(words=arm_words(), regs=st.lists(OPERANDS, min_size=8, max_size=8),
       ws=st.sampled_from([(0, 0), (0, 3), (2, 3), (1, 4)]),
       budgets=st.lists(st.integers(1, 200), min_size=1, max_size=12), precise=st.booleans())
def test_compiled_and_python_hooks_count_the_same(words, regs, ws, budgets, precise):
    assert _observe(True, words, regs, ws, budgets, precise) == _observe(False, words, regs, ws, budgets, precise)


@needs_hooks
def test_the_comparison_sees_a_difference():
    """A multiply whose Rs takes one more byte costs one cycle more: the observation tells
    the two apart (so the equality above can fail)."""
    mul = [0xE0000291, B_SELF]           # mul r0, r1, r2
    a = _observe(True, mul, [0, 3, 0xFF, 0, 0, 0, 0, 0], (0, 0), [20], False)
    b = _observe(True, mul, [0, 3, 0x100, 0, 0, 0, 0, 0], (0, 0), [20], False)
    assert a != b


@needs_hooks
def test_the_c_hook_costs_most_blocks_itself():
    """A loop: after its blocks are analysed once (by the Python hook), the C hook costs them."""
    loop = [0xE3A01064, 0xE2800001, 0xE2511001, 0x1AFFFFFC, B_SELF]   # mov r1,#100; 1: add r0,#1; subs r1,#1; bne 1b
    core = Arm7Core(compiled=True)
    core.map_flash(0, 0x1000, b"".join(w.to_bytes(4, "little") for w in loop))
    core.reset()
    core.run(5000)
    st_ = core.hook_stats()
    assert core.reg(0) == 100
    assert st_["compiled_blocks"] > 90 and st_["python_blocks"] < 10


def test_ci_builds_the_compiled_hooks():
    """In CI (.ci/run installs gcc and the Python headers) the extension must be built."""
    if os.environ.get("CI") and os.environ.get("INSFIL_PURE", "") in ("", "0"):
        assert core_mod.compiled_hooks_available()


def test_compiled_true_without_the_extension_is_a_clear_error(monkeypatch):
    from emulator.hw.arm7.errors import Arm7UsageError

    monkeypatch.setattr(core_mod, "_HOOKS", [None])
    with pytest.raises(Arm7UsageError, match="compiled hooks are not built"):
        Arm7Core(compiled=True)
    assert Arm7Core().compiled is False


@needs_hooks
@pytest.mark.parametrize("name,firmware,seconds", [
    ("stadium_paper", ["nav=bundled"], 8),
    ("sync_drift", ["nav=bundled"], 6),
    ("link_noise", ["nav=bundled"], 6),
    ("stadium_paper", ["inertial=bundled", "nav=bundled"], 4),
])
def test_bundled_nav_runs_are_byte_identical_compiled_and_pure(name, firmware, seconds, tmp_path):
    assert_compiled_and_pure_runs_agree(tmp_path, name, seconds, firmware)

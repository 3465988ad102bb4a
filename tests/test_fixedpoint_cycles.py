"""Cycle counts of hand-counted routines against the counter.

Each test writes out the instruction sequence it models, prices every instruction from the
ARM7TDMI timings (TRM, zero-wait-state memory: S = N = I = 1 cycle) and sums them by hand;
none of the sums comes from firmware_model.arm7_costs.
"""

from __future__ import annotations

import numpy as np
import pytest

from firmware_model import fixedpoint as fx
from firmware_model.arm7_costs import Op

# ARM7TDMI TRM timings, S = N = I = 1.
DP = 1  # data processing: 1S
DP_REG_SHIFT = 2  # 1S + 1I
DP_PC = 3  # 2S + 1N
B_TAKEN = 3  # 2S + 1N
B_NOT_TAKEN = 1  # 1S (condition false)
LDR = 3  # 1S + 1N + 1I
STR = 2  # 2N


def stm(n: int) -> int:
    return (n - 1) + 2  # (n-1)S + 2N


def ldm_pc(n: int) -> int:
    return (n + 1) + 2 + 1  # (n+1)S + 2N + 1I, n counting PC


def m_of(rs: int) -> int:
    """The TRM's early termination for signed multiplies, on the Rs operand's top bits."""
    bits = rs & 0xFFFFFFFF
    for m, top in ((1, 8), (2, 16), (3, 24)):
        upper = bits >> top
        if upper == 0 or upper == (1 << (32 - top)) - 1:
            return m
    return 4


def smull(rs: int) -> int:
    return 1 + m_of(rs) + 1  # 1S + (m+1)I


def smlal(rs: int) -> int:
    return 1 + m_of(rs) + 2  # 1S + (m+2)I


def test_early_termination_rule_and_ranges() -> None:
    from firmware_model.arm7_costs import mla_cycles, mul_cycles, mul_m, smlal_cycles, smull_cycles

    cases = {0: 1, 1: 1, -1: 1, 255: 1, 256: 2, -256: 1, -257: 2, 65535: 2, 65536: 3, -65536: 2,
             -65537: 3, 2**24 - 1: 3, 2**24: 4, -(2**24): 3, -(2**24) - 1: 4, 2**31 - 1: 4, -(2**31): 4}
    for rs, m in cases.items():
        assert m_of(rs) == m, rs
        assert mul_m(rs) == m, rs
    values = list(cases)
    assert {mul_cycles(v) for v in values} == {2, 3, 4, 5}
    assert {mla_cycles(v) for v in values} == {3, 4, 5, 6}
    assert {smull_cycles(v) for v in values} == {3, 4, 5, 6}
    assert {smlal_cycles(v) for v in values} == {4, 5, 6, 7}


def narrowing_1_31() -> int:
    # ADDS lo, lo, #1<<(s-1) ; ADC hi, hi, #0 ; MOV r, lo, LSR #s ; ORR r, r, hi, LSL #(32-s)
    # MOVS t, hi, ASR #(s-1) ; CMNNE t, #1 ; MVNNE r, hi, ASR #31 ; EORNE r, r, #0x80000000
    return 8 * DP


@pytest.mark.parametrize("b", [3, -3, 300, -70000, 2**23, 2**31 - 1])
def test_mul_is_smull_plus_narrowing(b: int) -> None:
    ctx = fx.FixedContext()
    fx.mul(ctx, 123456789, 30, b, 30, 30)  # shift 30
    assert ctx.counter.cycles == smull(b) + narrowing_1_31()
    ctx = fx.FixedContext()
    fx.mul(ctx, 123456789, 0, b, 0, 0)  # shift 0: CMP hi, lo, ASR #31 ; MVNNE ; EORNE
    assert ctx.counter.cycles == smull(b) + 3 * DP


def test_unsigned_early_termination_would_be_caught() -> None:
    # A cost model using UMULL's rule (only all-zero top bits terminate early) prices a
    # small negative Rs at m = 4; the signed rule gives m = 1. The hand count tells them apart.
    ctx = fx.FixedContext()
    fx.mul(ctx, 1000, 0, -2, 0, 0)
    unsigned_m = 4
    assert ctx.counter.cycles == 1 + 1 + 1 + 3  # SMULL with m = 1, then 3
    assert ctx.counter.cycles != 1 + unsigned_m + 1 + 3


def test_4x4_q31_matrix_multiply_hand_count() -> None:
    rng = np.random.default_rng(4)
    a = rng.integers(-(2**31), 2**31, (4, 4))
    # Rs operands of every size class, both signs: m = 1, 2, 3, 4.
    b = np.array([[5, -200, 40000, -70000],
                  [2**20, -(2**20), 2**30, -(2**31)],
                  [0, -1, 255, -256],
                  [65535, -65536, 2**24 - 1, 2**24]], dtype=np.int64)
    ctx = fx.FixedContext()
    r = fx.matmul(ctx, a, 31, b, 31, 31)

    # The routine, C = A B, 4 x 4, Q31 x Q31 -> Q31 (shift 31):
    cycles = B_TAKEN                      # BL matmul
    cycles += stm(9)                      # STMFD sp!, {r4-r11, lr}
    cycles += DP                          # MOV i, #0
    for i in range(4):
        cycles += DP                      # MOV j, #0
        for j in range(4):
            cycles += DP + DP             # MOV pa, rowA ; ADD pb, B, j, LSL #2
            cycles += DP + DP + DP        # MOV lo, #0 ; MOV hi, #0 ; ADD pend, pa, #16
            for k in range(4):
                cycles += LDR             # LDR a, [pa], #4
                cycles += LDR             # LDR b, [pb], #16
                cycles += smlal(int(b[k, j]))  # SMLAL lo, hi, a, b   (Rs = b)
                cycles += DP              # CMP pa, pend
                cycles += B_TAKEN if k < 3 else B_NOT_TAKEN  # BNE inner
            cycles += narrowing_1_31()    # round by 31, saturate
            cycles += STR                 # STR r, [pc], #4
            cycles += DP + DP             # ADD j, j, #1 ; CMP j, #4
            cycles += B_TAKEN if j < 3 else B_NOT_TAKEN  # BNE col
        cycles += DP                      # ADD rowA, rowA, #16
        cycles += DP + DP                 # ADD i, i, #1 ; CMP i, #4
        cycles += B_TAKEN if i < 3 else B_NOT_TAKEN  # BNE row
    cycles += ldm_pc(9)                   # LDMFD sp!, {r4-r11, pc}

    assert ctx.counter.cycles == cycles
    assert cycles == 1309  # written down once, so a change of the timings shows here too
    # The values are the scalar dot products, and the float estimate prices 64 MACs.
    assert r.tolist() == [[fx.dot(fx.FixedContext(), a[i].tolist(), 31, b[:, j].tolist(), 31, 31)
                           for j in range(4)] for i in range(4)]
    assert ctx.counter.ops[Op.MAC] == 64 and ctx.counter.ops[Op.NARROW] == 16
    assert ctx.counter.float_cycles == 64 * (182 + 144)
    assert ctx.counter.double_cycles == 64 * (231 + 224)


def clz32() -> int:
    # MOV c, #0 ; 4 x (CMP ; MOVLO ; ADDLO) ; CMP ; ADDLO
    return DP + 4 * 3 * DP + 2 * DP


def test_scalar_division_hand_count() -> None:
    # 3.0 / 7.0, both Q15.16, to Q7.24: k = 24 + 16 - 16 = 24.
    n, d = 3 << 16, 7 << 16
    ctx = fx.FixedContext()
    q = fx.div(ctx, n, 16, d, 16, 24)
    assert q == round(3 / 7 * 2**24)
    big_n = n << 24  # 3 * 2**40: 42 bits
    quotient_bits = big_n.bit_length() - d.bit_length() + 1  # 42 - 19 + 1
    assert quotient_bits == 24

    cycles = B_TAKEN                        # BL __fx_div
    cycles += stm(5)                        # STMFD sp!, {r4-r7, lr}
    cycles += DP                            # EOR r7, r0, r1          sign
    cycles += DP + B_NOT_TAKEN + DP         # CMP r1, #0 ; BEQ div_zero ; RSBMI r1, r1, #0
    cycles += DP + DP                       # CMP r0, #0 ; RSBMI r0, r0, #0
    cycles += DP                            # RSB r3, r2, #32
    cycles += DP_REG_SHIFT * 2              # MOV r4, r0, LSR r3 ; MOV r5, r0, LSL r2
    cycles += DP + B_NOT_TAKEN              # CMP r4, r1 ; BHS div_sat
    cycles += 3 * DP + clz32() + DP         # CLZ of the 64-bit N: pick a word, count, ADDEQ 32
    cycles += clz32()                       # CLZ of D
    cycles += 5 * DP                        # SUB ; ADDS ; MOVMI ; CMP ; MOVGT   (nbits 0..32)
    cycles += DP + 3 * DP_REG_SHIFT         # RSB ; R = N >> nbits, lo = N << (32 - nbits)
    cycles += DP + DP + DP_PC               # RSB ; ADD x5 ; ADD pc, pc, r3, LSL #2
    cycles += quotient_bits * 5 * DP        # ADDS ; ADCS ; CMPCC ; SUBCS ; ORRCS per bit
    cycles += 3 * DP                        # SUB ; CMP ; ADDHS      round half away
    cycles += 5 * DP                        # TEQ ; RSBMI ; EORS ; MVNMI ; EORMI   sign, saturate
    cycles += ldm_pc(5)                     # LDMFD sp!, {r4-r7, pc}

    assert ctx.counter.cycles == cycles == 90 + 5 * 24
    assert ctx.counter.float_cycles == 799 and ctx.counter.double_cycles == 1557


def test_division_cost_depends_on_operand_bit_lengths() -> None:
    def cost(n: int, fn: int, d: int, fd: int, fr: int) -> int:
        ctx = fx.FixedContext()
        fx.div(ctx, n, fn, d, fd, fr)
        return ctx.counter.cycles

    assert cost(1, 0, 2**30, 0, 0) == 90  # N < D: no quotient bit to develop
    assert cost(2**30, 0, 1, 0, 1) == 90 + 5 * 32  # clamped to 32 bits (then saturates)
    assert cost(1, 0, 3, 0, 30) == 90 + 5 * (31 - 2 + 1)
    # Quotient >= 2**32: early exit after BHS, then MVN ; EOR ; LDMFD.
    sat_path = (B_TAKEN + stm(5) + DP + DP + B_NOT_TAKEN + DP + DP + DP + DP + 2 * DP_REG_SHIFT
                + DP + B_TAKEN + DP + DP + ldm_pc(5))
    ctx = fx.FixedContext()
    assert fx.div(ctx, 2**30, 0, 1, 0, 2) == 2**31 - 1
    assert ctx.counter.cycles == sat_path == 35 and ctx.saturations == 1


def test_sin_hand_count() -> None:
    angle = (3 << 22) + 300  # interpolation fraction f = 300: m = 2
    seq = [LDR, DP, DP, LDR, LDR, DP, DP, DP, smull(300), DP, DP, DP, DP, DP]
    # LDR tb ; MOV i ; ADD p ; LDR t0 ; LDR t1 ; SUB d ; MOV f ; MOV f ; SMULL (Rs = f) ;
    # ADDS ; ADC ; MOV ; ORR ; ADD
    ctx = fx.FixedContext()
    fx.sin(ctx, angle)
    assert ctx.counter.cycles == sum(seq) == 23
    ctx = fx.FixedContext()
    fx.cos(ctx, angle)
    assert ctx.counter.cycles == sum(seq) + DP  # ADD a, a, #0x40000000 first


def test_elementwise_and_symmetric_costs() -> None:
    ctx = fx.FixedContext()
    fx.mat_add(ctx, np.zeros((3, 3), dtype=np.int64), np.ones((3, 3), dtype=np.int64))
    per = LDR + LDR + 3 * DP + STR + DP + B_TAKEN  # LDR ; LDR ; ADDS ; MVNVS ; EORVS ; STR ; CMP ; BNE
    want = B_TAKEN + stm(9) + DP + 9 * per - (B_TAKEN - B_NOT_TAKEN) + ldm_pc(9)
    assert ctx.counter.cycles == want
    # Symmetric: 6 of the 9 elements, one mirror STR for each of the 3 off-diagonal ones,
    # per row ADD ; ADD (row pointers) ; MOV j, i ; ADD i ; CMP ; BNE.
    ctx = fx.FixedContext()
    fx.mat_add(ctx, np.zeros((3, 3), dtype=np.int64), np.ones((3, 3), dtype=np.int64), symmetric=True)
    row = 5 * DP + B_TAKEN
    want = (B_TAKEN + stm(9) + DP + 3 * row - 2 + 6 * per - 3 * 2 + 3 * STR + ldm_pc(9))
    assert ctx.counter.cycles == want


def test_matmul_cost_is_the_dot_products_plus_loop_overhead() -> None:
    rng = np.random.default_rng(11)
    a = rng.integers(-(2**31), 2**31, (3, 5))
    b = rng.integers(-(2**20), 2**20, (5, 4))
    cm = fx.FixedContext()
    fx.matmul(cm, a, 30, b, 10, 30)
    cd = fx.FixedContext()
    for i in range(3):
        for j in range(4):
            fx.dot(cd, a[i].tolist(), 30, b[:, j].tolist(), 10, 30)
    per_element = DP + DP + STR + DP + DP + B_TAKEN  # pointers, STR, ADD j ; CMP ; BNE
    per_row = DP + DP + DP + DP + B_TAKEN
    overhead = (B_TAKEN + stm(9) + DP + ldm_pc(9) + 12 * per_element - 3 * 2 + 3 * per_row - 2)
    assert cm.counter.cycles == cd.counter.cycles + overhead
    assert cm.counter.float_cycles == cd.counter.float_cycles

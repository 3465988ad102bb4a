"""ARM7TDMI cycle costs of the fixed-point primitives, and their software-float equivalents.

Each primitive of :mod:`firmware_model.fixedpoint` is charged the cycles of one modelled
instruction sequence, listed in this module next to the function that counts it. The
sequences are what a careful hand-written (or well-compiled) ARM-state routine for the
operation looks like on an ARMv4T core: no CLZ, no QADD, no hardware divide, no FPU.

Instruction timings (ARM7TDMI Technical Reference Manual, instruction cycle timings, with
zero-wait-state memory so that S = N = I = 1 cycle; on the LPC2xxx the memory accelerator
gives roughly that at 60 MHz):

======================================  =======================  ======================
instruction                             TRM                       cycles here
======================================  =======================  ======================
data processing, immediate shift         1S                        1
data processing, register shift          1S + 1I                   2
data processing writing PC               2S + 1N                   3
conditional instruction, condition false 1S                        1
B, BL, BX (taken)                        2S + 1N                   3
LDR                                      1S + 1N + 1I              3 (5 into PC)
STR                                      2N                        2
LDM of n registers                       nS + 1N + 1I              n + 2
LDM of n registers including PC          (n+1)S + 2N + 1I          n + 4
STM of n registers                       (n-1)S + 2N               n + 1
MUL                                      1S + mI                   m + 1  (2..5)
MLA                                      1S + (m+1)I               m + 2  (3..6)
SMULL                                    1S + (m+1)I               m + 2  (3..6)
SMLAL                                    1S + (m+2)I               m + 3  (4..7)
======================================  =======================  ======================

Early termination (signed multiplies MUL, MLA, SMULL, SMLAL): ``m`` is the number of 8-bit
multiplier-array cycles, set by the **Rs** operand (the last source register):
m = 1 if Rs[31:8] are all 0 or all 1, 2 if Rs[31:16] are, 3 if Rs[31:24] are, else 4.
In every primitive the Rs operand is named (for ``mul(a, b)`` it is ``b``).

Software floating point (one vendor library on ARM7TDMI, HARDWARE.md): fadd 182, fmul 144,
fdiv 799, dadd 231, dmul 224, ddiv 1557 cycles. Each primitive has an equivalent mix of
float operations (``FLOAT_MIX``) from which :class:`~firmware_model.fixedpoint.CycleCounter`
estimates what the same computation would cost in single and double precision. The mixes
for sin, cos, atan2 and sqrt are estimates of a typical libm (polynomial after range
reduction), marked as such.

This module holds numbers and pure counting functions only; it validates nothing (the
callers in :mod:`firmware_model.fixedpoint` have checked their arguments).
"""

from __future__ import annotations

from enum import IntEnum
from typing import Final

# --- instruction timings -------------------------------------------------------------

DP: Final = 1  #: data processing with an immediate or immediate-shifted operand
DP_RSHIFT: Final = 2  #: data processing with a register-specified shift
DP_PC: Final = 3  #: data processing writing PC (computed jump)
COND_FALSE: Final = 1  #: any instruction whose condition fails
B: Final = 3  #: B, BL, BX taken
B_NOT_TAKEN: Final = 1  #: conditional branch not taken
LDR: Final = 3
LDR_PC: Final = 5
STR: Final = 2


def ldm(n: int, *, pc: bool = False) -> int:
    """Cycles of an LDM of ``n`` registers (``n`` counts PC when ``pc``)."""
    return n + 4 if pc else n + 2


def stm(n: int) -> int:
    """Cycles of an STM of ``n`` registers."""
    return n + 1


def mul_m(rs: int) -> int:
    """Multiplier-array cycles m (1..4) for a signed multiply whose Rs operand is ``rs``.

    ``rs`` is a signed 32-bit value. Rs[31:8] all 0 or all 1 means -2**8 <= rs < 2**8.
    """
    t = rs ^ (rs >> 31)  # all-ones top bits become all-zeros: one test covers both signs
    if t < 0x100:
        return 1
    if t < 0x10000:
        return 2
    if t < 0x1000000:
        return 3
    return 4


def mul_cycles(rs: int) -> int:
    """MUL Rd, Rm, Rs."""
    return 1 + mul_m(rs)


def mla_cycles(rs: int) -> int:
    """MLA Rd, Rm, Rs, Rn."""
    return 2 + mul_m(rs)


def smull_cycles(rs: int) -> int:
    """SMULL RdLo, RdHi, Rm, Rs."""
    return 2 + mul_m(rs)


def smlal_cycles(rs: int) -> int:
    """SMLAL RdLo, RdHi, Rm, Rs."""
    return 3 + mul_m(rs)


#: m as a function of bit_length(rs ^ (rs >> 31)) (0..31): the fast path of mul_m.
M_BY_BITLEN: Final[tuple[int, ...]] = tuple(1 if n <= 8 else 2 if n <= 16 else 3 if n <= 24 else 4 for n in range(33))

# --- software floating point (HARDWARE.md) ----------------------------------------------

FADD: Final = 182
FMUL: Final = 144
FDIV: Final = 799
DADD: Final = 231
DMUL: Final = 224
DDIV: Final = 1557

# --- call overheads ---------------------------------------------------------------------

#: A leaf subroutine saving ``n`` registers including LR: BL + STMFD + LDMFD (with PC).
def call_cycles(saved: int) -> int:
    """BL, STMFD sp!, {saved registers incl. LR}, ..., LDMFD sp!, {... , PC}."""
    return B + stm(saved) + ldm(saved, pc=True)


#: Matrix routines save r4-r11 and LR (9 registers).
MATRIX_CALL: Final = call_cycles(9)

# --- scalar sequences -------------------------------------------------------------------

#: ADDS r, a, b ; MVNVS r, a, ASR #31 ; EORVS r, r, #0x80000000
#: (on overflow the result takes the sign of a: ~(a >> 31) ^ 0x80000000 is MAX for a >= 0)
ADD_SAT: Final = 3
SUB_SAT: Final = 3  #: SUBS ; MVNVS ; EORVS
NEG_SAT: Final = 2  #: RSBS r, a, #0 ; MVNVS r, #0x80000000 (only -2**31 overflows)
ABS_SAT: Final = 3  #: CMP a, #0 ; RSBSMI r, a, #0 ; MVNVS r, #0x80000000
ANGLE_ADD: Final = 1  #: ADD (a binary angle wraps for free)


def convert_cycles(delta: int) -> int:
    """Change of Q format by ``delta`` = f_to - f_from fractional bits.

    delta > 0: MOV r, a, LSL #d ; CMP a, r, ASR #d ; MVNNE r, a, ASR #31 ; EORNE r, r, #MIN  (4)
    delta < 0: MOVS r, a, ASR #s ; ADC r, r, #0  (the carry out of the shift is bit s-1:
               round half up without the overflow a + 2**(s-1) could cause)              (2)
    delta = 0: no instruction.
    """
    if delta > 0:
        return 4
    if delta < 0:
        return 2
    return 0


def narrow_cycles(shift: int) -> int:
    """Round a 64-bit accumulator (hi:lo) right by ``shift`` bits and saturate to 32 bits.

    shift 0:      CMP hi, lo, ASR #31 ; MVNNE lo, hi, ASR #31 ; EORNE lo, lo, #MIN        (3)
    shift 1..31:  ADDS lo, lo, #1<<(s-1) ; ADC hi, hi, #0 ; MOV r, lo, LSR #s ;
                  ORR r, r, hi, LSL #(32-s) ; MOVS t, hi, ASR #(s-1) ; CMNNE t, #1 ;
                  MVNNE r, hi, ASR #31 ; EORNE r, r, #MIN                                  (8)
    shift 32:     ADDS lo, lo, #1<<31 ; ADCS r, hi, #0 ; MVNVS r, hi, ASR #31 ; EORVS r, r, #MIN (4)
    shift 33..62: ADD t, hi, #1<<(s-33) ; MOV r, t, ASR #(s-32)  (cannot overflow)         (2)
    """
    if shift == 0:
        return 3
    if shift <= 31:
        return 8
    if shift == 32:
        return 4
    return 2


def wrap_narrow_cycles(shift: int) -> int:
    """Round right by ``shift`` and keep the low 32 bits (binary angles: no saturation).

    shift 1..31: ADDS lo ; ADC hi ; MOV r, lo, LSR ; ORR r, r, hi, LSL (4); 32: ADDS ; ADC (2);
    33..62: ADD ; MOV (2).
    """
    return 4 if shift <= 31 else 2


def mul_cost(rs: int, shift: int) -> int:
    """SMULL lo, hi, a, b (Rs = b) followed by the narrowing of ``narrow_cycles``."""
    return smull_cycles(rs) + narrow_cycles(shift)


#: Per element of a dot product: LDR a, [pa], #4 ; LDR b, [pb], #stride ; SMLAL lo, hi, a, b ;
#: CMP pa, pend ; BNE loop. This is the part without m (SMLAL's m is added per element);
#: the last iteration's BNE falls through (1 cycle instead of 3).
DOT_ELEMENT: Final = LDR + LDR + 3 + DP + B
#: MOV lo, #0 ; MOV hi, #0 ; ADD pend, pa, n, LSL #2
DOT_SETUP: Final = 3
#: Saved by the fall-through of the last BNE.
LOOP_EXIT_SAVING: Final = B - B_NOT_TAKEN


def dot_cycles(n: int, m_sum: int, shift: int) -> int:
    """A dot product of ``n`` >= 1 elements whose Rs operands have m values summing to m_sum."""
    return DOT_SETUP + n * DOT_ELEMENT + m_sum - LOOP_EXIT_SAVING + narrow_cycles(shift)


#: Matrix product around each dot product: MOV pa, rowA ; ADD pb, B, j, LSL #2 (2), then
#: STR r, [pc], #4 (2), then the j loop ADD j ; CMP j, p ; BNE (5, 3 on the row's last).
MATMUL_ELEMENT: Final = 2 + STR + DP + DP + B
#: Per row: ADD rowA, rowA, #4k ; MOV j, #0 ; ADD i ; CMP i, n ; BNE (7, 5 on the last row).
MATMUL_ROW: Final = DP + DP + DP + DP + B
#: MOV i, #0 inside a routine that saves r4-r11, lr.
MATMUL_SETUP: Final = MATRIX_CALL + DP
#: The lower-triangle copy of a symmetric result: STR r, [pm], #4n for each j > i.
MIRROR_STORE: Final = STR


def matmul_cycles(rows: int, cols: int, inner: int, m_sum: int, shift: int) -> int:
    """C = A B (rows x inner)(inner x cols): m_sum is the sum of m over every SMLAL executed."""
    elements = rows * cols
    per_element = DOT_SETUP + inner * DOT_ELEMENT - LOOP_EXIT_SAVING + narrow_cycles(shift) + MATMUL_ELEMENT
    return (
        MATMUL_SETUP
        + rows * MATMUL_ROW
        - LOOP_EXIT_SAVING
        + elements * per_element
        - rows * LOOP_EXIT_SAVING
        + m_sum
    )


def matmul_sym_cycles(n: int, inner: int, m_sum: int, shift: int) -> int:
    """The upper triangle (j >= i) of an n x n product, mirrored into the lower triangle."""
    elements = n * (n + 1) // 2
    per_element = DOT_SETUP + inner * DOT_ELEMENT - LOOP_EXIT_SAVING + narrow_cycles(shift) + MATMUL_ELEMENT
    return (
        MATMUL_SETUP
        + n * MATMUL_ROW
        - LOOP_EXIT_SAVING
        + elements * per_element
        - n * LOOP_EXIT_SAVING
        + (elements - n) * MIRROR_STORE
        + m_sum
    )


#: Element-wise saturating add or subtract: LDR ; LDR ; ADDS ; MVNVS ; EORVS ; STR ; CMP ; BNE.
ELEMENTWISE: Final = LDR + LDR + ADD_SAT + STR + DP + B
#: ADD pend, pa, count, LSL #2.
ELEMENTWISE_SETUP: Final = MATRIX_CALL + DP


def elementwise_cycles(count: int) -> int:
    """A flat loop over ``count`` >= 1 elements of two arrays."""
    return ELEMENTWISE_SETUP + count * ELEMENTWISE - LOOP_EXIT_SAVING


#: Symmetric variant: nested loops over j >= i, one mirror store per off-diagonal element,
#: and per row: ADD row pointers (2) ; MOV j, i ; ADD i ; CMP ; BNE.
SYM_ROW: Final = DP + DP + DP + DP + DP + B


def elementwise_sym_cycles(n: int) -> int:
    """The upper triangle of two n x n arrays, mirrored."""
    elements = n * (n + 1) // 2
    return (
        ELEMENTWISE_SETUP
        + n * SYM_ROW
        - LOOP_EXIT_SAVING
        + elements * ELEMENTWISE
        - n * LOOP_EXIT_SAVING
        + (elements - n) * MIRROR_STORE
    )


#: Rank-one update p_ij -/+ round(u_i v_j): per element LDR v_j ; SMULL (Rs = v_j) ;
#: narrowing ; LDR p_ij ; SUBS/ADDS ; MVNVS ; EORVS ; STR ; CMP ; BNE (without m and narrowing).
OUTER_ELEMENT: Final = LDR + 2 + LDR + SUB_SAT + STR + DP + B
#: Per row: LDR u_i ; ADD row pointers (2) ; MOV j ; ADD i ; CMP ; BNE.
OUTER_ROW: Final = LDR + DP + DP + DP + DP + DP + B


def outer_cycles(rows: int, cols: int, m_sum: int, shift: int, *, symmetric: bool) -> int:
    """P -/+ u v^T narrowed by ``shift``; m_sum over every SMULL executed."""
    if symmetric:
        elements = rows * (rows + 1) // 2
        mirror = (elements - rows) * MIRROR_STORE
    else:
        elements = rows * cols
        mirror = 0
    return (
        MATMUL_SETUP
        + rows * OUTER_ROW
        - LOOP_EXIT_SAVING
        + elements * (OUTER_ELEMENT + narrow_cycles(shift))
        - rows * LOOP_EXIT_SAVING
        + mirror
        + m_sum
    )


#: Vector times scalar: LDR v_i ; SMULL (Rs = c) ; narrowing ; STR ; CMP ; BNE.
SCALE_ELEMENT: Final = LDR + 2 + STR + DP + B
#: LDR c (the scalar) ; ADD pend.
SCALE_SETUP: Final = MATRIX_CALL + LDR + DP


def scale_cycles(count: int, m: int, shift: int) -> int:
    """``count`` >= 1 elements each multiplied by one scalar whose m is ``m``."""
    return SCALE_SETUP + count * (SCALE_ELEMENT + m + narrow_cycles(shift)) - LOOP_EXIT_SAVING


# --- division -----------------------------------------------------------------------------
#
# The longer routines are written out as (instruction, cycles) sequences; the constants are
# their sums, so the listing and the count cannot drift apart.

Sequence = tuple[tuple[str, int], ...]


def total(seq: Sequence) -> int:
    """Cycles of a straight-line instruction sequence."""
    return sum(c for _, c in seq)


#: Software count-leading-zeros of a 32-bit word x (ARMv4T has no CLZ).
CLZ32_SEQUENCE: Final[Sequence] = (
    ("MOV c, #0", DP),
    ("CMP x, #0x10000", DP), ("MOVLO x, x, LSL #16", DP), ("ADDLO c, c, #16", DP),
    ("CMP x, #0x1000000", DP), ("MOVLO x, x, LSL #8", DP), ("ADDLO c, c, #8", DP),
    ("CMP x, #0x10000000", DP), ("MOVLO x, x, LSL #4", DP), ("ADDLO c, c, #4", DP),
    ("CMP x, #0x40000000", DP), ("MOVLO x, x, LSL #2", DP), ("ADDLO c, c, #2", DP),
    ("CMP x, #0x80000000", DP), ("ADDLO c, c, #1", DP),
)
CLZ32: Final = total(CLZ32_SEQUENCE)
#: Of a 64-bit hi:lo: pick the word, count, add 32 if it was lo.
CLZ64_SEQUENCE: Final[Sequence] = (
    ("CMP hi, #0", DP), ("MOVEQ x, lo", DP), ("MOVNE x, hi", DP),
    *CLZ32_SEQUENCE,
    ("ADDEQ c, c, #32", DP),
)
CLZ64: Final = total(CLZ64_SEQUENCE)

#: The signed Q division __fx_div(n, d, k) = round(n * 2**k / d), ties away from zero:
#: r0 = n, r1 = d, r2 = k. Everything before the quotient-bit loop, on the normal path.
DIV_HEAD_SEQUENCE: Final[Sequence] = (
    ("BL __fx_div", B),
    ("STMFD sp!, {r4-r7, lr}", stm(5)),
    ("EOR r7, r0, r1            ; sign of the quotient in bit 31", DP),
    ("CMP r1, #0", DP),
    ("BEQ div_zero", B_NOT_TAKEN),
    ("RSBMI r1, r1, #0          ; D = |d|", DP),
    ("CMP r0, #0", DP),
    ("RSBMI r0, r0, #0          ; |n| as an unsigned word", DP),
    ("RSB r3, r2, #32", DP),
    ("MOV r4, r0, LSR r3        ; hi of N = |n| << k", DP_RSHIFT),
    ("MOV r5, r0, LSL r2        ; lo of N", DP_RSHIFT),
    ("CMP r4, r1                ; hi >= D: quotient >= 2**32", DP),
    ("BHS div_sat", B_NOT_TAKEN),
    *CLZ64_SEQUENCE,  # of N
    *CLZ32_SEQUENCE,  # of D
    ("SUB r6, cD, cN            ; nbits = bitlen(N) - bitlen(D) + 1 = cD - cN + 33", DP),
    ("ADDS r6, r6, #33", DP),
    ("MOVMI r6, #0              ; clamped to 0..32", DP),
    ("CMP r6, #32", DP),
    ("MOVGT r6, #32", DP),
    ("RSB r3, r6, #32           ; R = N >> nbits, lo = N << (32 - nbits)", DP),
    ("MOV R, r4, LSL r3", DP_RSHIFT),
    ("ORR R, R, r5, LSR r6", DP_RSHIFT),
    ("MOV r5, r5, LSL r3", DP_RSHIFT),
    ("RSB r3, r6, #32           ; skip 32 - nbits unrolled steps", DP),
    ("ADD r3, r3, r3, LSL #2    ; 5 instructions per step", DP),
    ("ADD pc, pc, r3, LSL #2", DP_PC),
)
DIV_HEAD: Final = total(DIV_HEAD_SEQUENCE)
#: One unrolled step per quotient bit (the carry out of ADCS covers a 33-bit remainder).
DIV_STEP_SEQUENCE: Final[Sequence] = (
    ("ADDS r5, r5, r5           ; next dividend bit out of lo", DP),
    ("ADCS R, R, R              ; into the remainder", DP),
    ("CMPCC R, r1", DP),
    ("SUBCS R, R, r1", DP),
    ("ORRCS r5, r5, #1          ; quotient bit into lo", DP),
)
DIV_STEP: Final = total(DIV_STEP_SEQUENCE)
#: Rounding, sign, saturation, return.
DIV_TAIL_SEQUENCE: Final[Sequence] = (
    ("SUB r3, r1, R             ; round up if R >= D - R (2R >= D, without forming 2R)", DP),
    ("CMP R, r3", DP),
    ("ADDHS r5, r5, #1", DP),
    ("TEQ r7, #0", DP),
    ("RSBMI r5, r5, #0", DP),
    ("EORS r3, r5, r7           ; sign disagrees: saturate", DP),
    ("MVNMI r5, r7, ASR #31", DP),
    ("EORMI r5, r5, #0x80000000", DP),
    ("LDMFD sp!, {r4-r7, pc}", ldm(5, pc=True)),
)
DIV_TAIL: Final = total(DIV_TAIL_SEQUENCE)
#: hi >= D: the quotient does not fit 32 bits; saturate with the quotient's sign.
DIV_SAT_SEQUENCE: Final[Sequence] = (
    *DIV_HEAD_SEQUENCE[:12],
    ("BHS div_sat", B),
    ("MVN r0, r7, ASR #31", DP),
    ("EOR r0, r0, #0x80000000", DP),
    ("LDMFD sp!, {r4-r7, pc}", ldm(5, pc=True)),
)
DIV_SAT_PATH: Final = total(DIV_SAT_SEQUENCE)


def div_cycles(nbits: int) -> int:
    """__fx_div on the normal path with ``nbits`` (0..32) quotient bits to develop."""
    return DIV_HEAD + DIV_STEP * nbits + DIV_TAIL


def div_quotient_bits(dividend: int, divisor: int) -> int:
    """Quotient bits the loop develops: bitlen(N) - bitlen(D) + 1, clamped to 0..32."""
    n = dividend.bit_length() - divisor.bit_length() + 1
    return 0 if n < 0 else 32 if n > 32 else n


# --- square root --------------------------------------------------------------------------

#: __fx_sqrt(x, j) = round(sqrt(x * 2**j)), bit by bit, two radicand bits per result bit.
SQRT_HEAD_SEQUENCE: Final[Sequence] = (
    ("BL __fx_sqrt", B),
    ("STMFD sp!, {r4-r6, lr}", stm(4)),
    ("CMP r0, #0", DP),
    ("BLE sqrt_nonpositive", B_NOT_TAKEN),
    ("MOV hi, r0, LSR #(32-j)   ; N = x << j, j a call-site constant", DP),
    ("MOV lo, r0, LSL #j", DP),
    *CLZ64_SEQUENCE,
    ("RSB t, c, #65             ; result bits = ceil(bitlen(N) / 2)", DP),
    ("MOV t, t, LSR #1", DP),
    ("RSB s, t, #32             ; rem = N >> 2t, lo = N << (64 - 2t)", DP),
    ("MOV rem, hi, LSL s", DP_RSHIFT),
    ("ORR rem, rem, lo, LSR t", DP_RSHIFT),
    ("MOV lo, lo, LSL s", DP_RSHIFT),
    ("RSB s, t, #32             ; skip 32 - t unrolled steps", DP),
    ("ADD s, s, s, LSL #3       ; 9 instructions per step", DP),
    ("ADD pc, pc, s, LSL #2", DP_PC),
)
SQRT_STEP_SEQUENCE: Final[Sequence] = (
    ("ADDS lo, lo, lo", DP), ("ADC rem, rem, rem", DP),
    ("ADDS lo, lo, lo", DP), ("ADC rem, rem, rem", DP),
    ("MOV t, root, LSL #2", DP), ("ORR t, t, #1", DP),
    ("CMP rem, t", DP), ("SUBHS rem, rem, t", DP),
    ("ADC root, root, root", DP),
)
SQRT_TAIL_SEQUENCE: Final[Sequence] = (
    ("CMP rem, root             ; rem > root: round up (no ties exist)", DP),
    ("ADDHI root, root, #1", DP),
    ("CMP root, #0x80000000", DP),
    ("MVNHS root, #0x80000000   ; saturate", DP),
    ("LDMFD sp!, {r4-r6, pc}", ldm(4, pc=True)),
)
SQRT_NONPOSITIVE_SEQUENCE: Final[Sequence] = (
    ("BL __fx_sqrt", B),
    ("STMFD sp!, {r4-r6, lr}", stm(4)),
    ("CMP r0, #0", DP),
    ("BLE sqrt_nonpositive", B),
    ("MOV r0, #0", DP),
    ("LDMFD sp!, {r4-r6, pc}", ldm(4, pc=True)),
)
SQRT_FIXED: Final = total(SQRT_HEAD_SEQUENCE) + total(SQRT_TAIL_SEQUENCE)
SQRT_STEP: Final = total(SQRT_STEP_SEQUENCE)
SQRT_NONPOSITIVE: Final = total(SQRT_NONPOSITIVE_SEQUENCE)


def sqrt_cycles(result_bits: int) -> int:
    """__fx_sqrt developing ``result_bits`` (0..32) bits of the root."""
    return SQRT_FIXED + SQRT_STEP * result_bits


# --- trigonometry ---------------------------------------------------------------------------

#: sin(a), inline, a 1025-entry Q1.30 table and linear interpolation on the low 22 bits.
#: The SMULL's m (Rs = f, the fraction) is added per call.
SIN_SEQUENCE: Final[Sequence] = (
    ("LDR tb, =sin_table", LDR),
    ("MOV i, a, LSR #22", DP),
    ("ADD p, tb, i, LSL #2", DP),
    ("LDR t0, [p]", LDR),
    ("LDR t1, [p, #4]", LDR),
    ("SUB d, t1, t0", DP),
    ("MOV f, a, LSL #10", DP),
    ("MOV f, f, LSR #10", DP),
    ("SMULL lo, hi, d, f        ; + m(f)", 2),
    ("ADDS lo, lo, #1<<21", DP),
    ("ADC hi, hi, #0", DP),
    ("MOV lo, lo, LSR #22", DP),
    ("ORR lo, lo, hi, LSL #10", DP),
    ("ADD r, t0, lo", DP),
)
SIN: Final = total(SIN_SEQUENCE)
#: cos(a) = sin(a + 2**30): one ADD first; the low 22 bits (f, and so m) are unchanged.
COS: Final = SIN + DP
#: sincos: sin's sequence, then the cosine's pair from index (i + 256) mod 1024 with the
#: same table base and fraction.
SINCOS_SECOND_SEQUENCE: Final[Sequence] = (
    ("ADD i2, i, #256", DP),
    ("BIC i2, i2, #0x400        ; mod 1024 (0x3FF is no immediate)", DP),
    ("ADD p2, tb, i2, LSL #2", DP),
    ("LDR u0, [p2]", LDR),
    ("LDR u1, [p2, #4]", LDR),
    ("SUB d, u1, u0", DP),
    ("SMULL lo, hi, d, f        ; + m(f)", 2),
    ("ADDS lo, lo, #1<<21", DP),
    ("ADC hi, hi, #0", DP),
    ("MOV lo, lo, LSR #22", DP),
    ("ORR lo, lo, hi, LSL #10", DP),
    ("ADD c, u0, lo", DP),
)
SINCOS_SECOND: Final = total(SINCOS_SECOND_SEQUENCE)

#: atan2 by CORDIC vectoring, CORDIC_STEPS iterations.
CORDIC_STEPS: Final = 20
#: One unrolled iteration (i an immediate shift; i = 0 uses the plain register).
CORDIC_STEP_SEQUENCE: Final[Sequence] = (
    ("CMP y, #0", DP),
    ("MOV t, x", DP),
    ("ADDGE x, x, y, ASR #i", DP),
    ("SUBGE y, y, t, ASR #i", DP),
    ("SUBLT x, x, y, ASR #i", DP),
    ("ADDLT y, y, t, ASR #i", DP),
    ("LDR a, [tab], #4", LDR),
    ("ADDGE z, z, a", DP),
    ("SUBLT z, z, a", DP),
)
CORDIC_STEP: Final = total(CORDIC_STEP_SEQUENCE)
ATAN2_HEAD_SEQUENCE: Final[Sequence] = (
    ("BL __fx_atan2", B),
    ("STMFD sp!, {r4-r8, lr}", stm(6)),
    ("MOVS ax, x", DP), ("RSBMI ax, ax, #0", DP),
    ("MOVS ay, y", DP), ("RSBMI ay, ay, #0", DP),
    ("CMP ax, ay", DP), ("MOVLO ax, ay", DP),
    ("CMP ax, #0", DP),
    ("BEQ atan2_zero", B_NOT_TAKEN),
    *CLZ32_SEQUENCE,
    ("SUBS s, c, #2             ; normalise max(|x|,|y|) to [2**28, 2**29)", DP),
    ("MOVGT x, x, LSL s", DP_RSHIFT), ("MOVGT y, y, LSL s", DP_RSHIFT),
    ("RSBLT s, s, #0", DP), ("MOVLT x, x, ASR s", DP), ("MOVLT y, y, ASR s", DP),
    ("CMP x, #0                 ; rotate by pi into x >= 0", DP),
    ("RSBLT x, x, #0", DP), ("RSBLT y, y, #0", DP),
    ("MOVLT z, #0x80000000", DP), ("MOVGE z, #0", DP),
    ("LDR tab, =atan_table", LDR),
)
ATAN2_TAIL_SEQUENCE: Final[Sequence] = (
    ("MOV r0, z", DP),
    ("LDMFD sp!, {r4-r8, pc}", ldm(6, pc=True)),
)
ATAN2_FIXED: Final = total(ATAN2_HEAD_SEQUENCE) + total(ATAN2_TAIL_SEQUENCE)
ATAN2_ZERO_SEQUENCE: Final[Sequence] = (
    *ATAN2_HEAD_SEQUENCE[:9],
    ("BEQ atan2_zero", B),
    ("MOV r0, #0", DP),
    ("LDMFD sp!, {r4-r8, pc}", ldm(6, pc=True)),
)
ATAN2_ZERO: Final = total(ATAN2_ZERO_SEQUENCE)


def atan2_cycles() -> int:
    """CORDIC atan2 for a non-zero vector (data-independent)."""
    return ATAN2_FIXED + CORDIC_STEPS * CORDIC_STEP


#: rad_to_angle: LDR k, =2**32/pi (3) ; SMULL lo, hi, k, r (Rs = r: 2 + m) ; wrap narrowing.
RAD_TO_ANGLE: Final = LDR + 2
#: angle_to_rad: LDR k, =pi*2**29 (3) ; SMULL lo, hi, k, a (Rs = a: 2 + m) ; saturating narrowing.
ANGLE_TO_RAD: Final = LDR + 2


# --- operation kinds and their float equivalents --------------------------------------------


class Op(IntEnum):
    """Kinds of primitive operation, counted per kind in ``CycleCounter.ops``."""

    ADD = 0
    SUB = 1
    NEG = 2
    ABS = 3
    CONVERT = 4
    MUL = 5
    MAC = 6
    NARROW = 7
    DIV = 8
    SQRT = 9
    SIN = 10
    COS = 11
    SINCOS = 12
    ATAN2 = 13
    ANGLE_ADD = 14
    RAD_TO_ANGLE = 15
    ANGLE_TO_RAD = 16


#: Per kind: (single adds, single muls, single divs, double adds, double muls, double divs).
#: A float filter does the same arithmetic: an add is an fadd, a multiply-accumulate an
#: fmul and an fadd, a change of Q format or a narrowing nothing, an angle add an fadd and
#: a wrap compare-and-subtract (a second fadd). Estimates (no source): sinf = Cody-Waite
#: reduction (2 fmul, 2 fadd) + degree-7 odd polynomial (4 fmul, 3 fadd); sin (double) =
#: 3 dmul, 3 dadd + degree-13 (7 dmul, 6 dadd); sincos shares the reduction; atan2f =
#: 1 fdiv + 7 fmul + 5 fadd, atan2 = 1 ddiv + 12 dmul + 10 dadd; sqrt is priced as one
#: division.
FLOAT_MIX: Final[dict[Op, tuple[int, int, int, int, int, int]]] = {
    Op.ADD: (1, 0, 0, 1, 0, 0),
    Op.SUB: (1, 0, 0, 1, 0, 0),
    Op.NEG: (0, 0, 0, 0, 0, 0),
    Op.ABS: (0, 0, 0, 0, 0, 0),
    Op.CONVERT: (0, 0, 0, 0, 0, 0),
    Op.MUL: (0, 1, 0, 0, 1, 0),
    Op.MAC: (1, 1, 0, 1, 1, 0),
    Op.NARROW: (0, 0, 0, 0, 0, 0),
    Op.DIV: (0, 0, 1, 0, 0, 1),
    Op.SQRT: (0, 0, 1, 0, 0, 1),
    Op.SIN: (5, 6, 0, 9, 10, 0),
    Op.COS: (5, 6, 0, 9, 10, 0),
    Op.SINCOS: (8, 10, 0, 15, 17, 0),
    Op.ATAN2: (5, 7, 1, 10, 12, 1),
    Op.ANGLE_ADD: (2, 0, 0, 2, 0, 0),
    Op.RAD_TO_ANGLE: (0, 0, 0, 0, 0, 0),
    Op.ANGLE_TO_RAD: (0, 0, 0, 0, 0, 0),
}

#: Software single-float cycles per operation kind, indexed by Op.
FLOAT_CYCLES: Final[tuple[int, ...]] = tuple(
    FLOAT_MIX[op][0] * FADD + FLOAT_MIX[op][1] * FMUL + FLOAT_MIX[op][2] * FDIV for op in Op
)
#: Software double-float cycles per operation kind, indexed by Op.
DOUBLE_CYCLES: Final[tuple[int, ...]] = tuple(
    FLOAT_MIX[op][3] * DADD + FLOAT_MIX[op][4] * DMUL + FLOAT_MIX[op][5] * DDIV for op in Op
)

"""The ARM7TDMI-S core: every row of the TRM's cycle table on hand-assembled sequences.

Each case runs ``setup; body; stop`` and ``setup; stop`` (the baseline) from flash with
zero wait states and takes the difference, so the expected count is the body's alone,
computed by hand from the ARM7TDMI TRM (S, N, I one cycle each) in the table below. Every
case runs twice: through the block-cost fast path and the per-instruction reference.
"""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from emulator.hw.arm7.core import FIQ, IRQ, Arm7Core
from emulator.hw.arm7.errors import (
    Arm7Fault,
    DataAbortFault,
    FlashWriteFault,
    PrefetchAbortFault,
    UndefinedInstructionFault,
)
from emulator.hw.errors import HardwareError
from tests.arm7_asm import assemble

# every test here on both cycle hooks, compiled and Python (conftest.arm7_backend)
pytestmark = pytest.mark.usefixtures("arm7_backend")

STOP = 0x50000000
SRAM = 0x40000000

VECTORS = """
    b 10f              @ reset
    b .                @ undefined
    movs pc, lr        @ SWI: return (2S+1N)
    b .                @ prefetch abort
    b .                @ data abort
    nop
    subs pc, lr, #4    @ IRQ: return
    subs pc, lr, #4    @ FIQ: return
10:
    ldr r7, =0x50000000
"""

STOP_ARM = """
    str r0, [r7]
    b .
    .ltorg
"""

TO_THUMB = """
    adr r0, 20f + 1
    bx r0
    .thumb
20:
"""

STOP_THUMB = """
    str r0, [r7]
    b .
    .align 2
    .ltorg
"""


class StopDevice:
    def __init__(self) -> None:
        self.core: Arm7Core | None = None
        self.writes = 0

    def read(self, offset: int, size: int) -> int:
        return 0

    def write(self, offset: int, size: int, value: int) -> None:
        assert self.core is not None
        self.writes += 1
        self.seen = (self.core.access_cycle(), [self.core.reg(n) for n in range(7)])
        self.core.request_stop()


def make_core(image: bytes, *, reference: bool = False, ws: tuple[int, int] = (0, 0), precise: bool = False) -> Arm7Core:
    core = Arm7Core(reference=reference, precise_stops=precise)
    core.map_flash(0, 0x80000, image)
    core.map_ram(SRAM, 0x8000)
    dev = StopDevice()
    dev.core = core
    core.map_mmio(STOP, 0x1000, dev)
    core.set_flash_wait(*ws)
    core.reset()
    STOPS[id(core)] = dev
    return core


STOPS: dict[int, StopDevice] = {}


def run_source(src: str, *, reference: bool = False, ws: tuple[int, int] = (0, 0)) -> Arm7Core:
    core = make_core(assemble(src), reference=reference, ws=ws)
    core.run(10**6)
    return core


def program(setup: str, body: str, thumb: bool) -> str:
    if "9:" not in body:
        body = body + "\n9:\n"
    if thumb:
        return VECTORS + setup + "\n" + TO_THUMB + body + "\n" + STOP_THUMB
    return VECTORS + setup + "\n" + body + "\n" + STOP_ARM


def body_cycles(setup: str, body: str, *, thumb: bool = False, reference: bool = False, ws: tuple[int, int] = (0, 0)) -> int:
    full = run_source(program(setup, body, thumb), reference=reference, ws=ws)
    base = run_source(program(setup, "9:\n", thumb), reference=reference, ws=ws)
    return full.cycles - base.cycles


# (name, setup, body, expected cycles: the TRM's count by hand)
ARM_ROWS = [
    ("data processing: 1S", "", "add r0, r1, r2", 1),
    ("data processing, register-specified shift: 1S+1I", "mov r3, #2", "add r0, r1, r2, lsl r3", 2),
    ("data processing writing PC: 2S+1N", "adr r4, 9f", "mov pc, r4\n nop\n9:", 3),
    ("data processing writing PC, register shift: 2S+1N+1I", "adr r4, 9f\n mov r5, #0\n mov r6, #0",
     "add pc, r4, r5, lsl r6\n nop\n9:", 4),
    ("MRS: 1S", "", "mrs r0, cpsr", 1),
    ("MSR: 1S", "mrs r0, cpsr", "msr cpsr_f, r0", 1),
    ("LDR: 1S+1N+1I", "ldr r8, =0x40000000", "ldr r0, [r8]", 3),
    ("LDRB: 1S+1N+1I", "ldr r8, =0x40000000", "ldrb r0, [r8, #1]", 3),
    ("LDRH: 1S+1N+1I", "ldr r8, =0x40000000", "ldrh r0, [r8, #2]", 3),
    ("LDRSB: 1S+1N+1I", "ldr r8, =0x40000000", "ldrsb r0, [r8, #1]", 3),
    ("LDR into PC: 2S+2N+1I", "ldr r8, =0x40000000\n adr r9, 9f\n str r9, [r8]", "ldr pc, [r8]\n nop\n9:", 5),
    ("STR: 2N", "ldr r8, =0x40000000", "str r0, [r8]", 2),
    ("STRH: 2N", "ldr r8, =0x40000000", "strh r0, [r8]", 2),
    ("LDM of 3: 3S+1N+1I", "ldr r8, =0x40000000", "ldmia r8, {r0-r2}", 5),
    ("LDM of 1: 1S+1N+1I", "ldr r8, =0x40000000", "ldmia r8, {r0}", 3),
    ("LDM with PC, 2 registers: 3S+2N+1I", "ldr r8, =0x40000000\n adr r9, 9f\n str r9, [r8, #4]",
     "ldmia r8, {r0, pc}\n nop\n9:", 6),
    ("STM of 3: 2S+2N", "ldr r8, =0x40000000", "stmia r8, {r0-r2}", 4),
    ("STM of 1: 2N", "ldr r8, =0x40000000", "stmia r8, {r0}", 2),
    ("STM of 8: 7S+2N", "ldr r8, =0x40000000", "stmia r8, {r0-r6, r9}", 9),
    ("SWP: 1S+2N+1I", "ldr r8, =0x40000000", "swp r0, r1, [r8]", 4),
    ("B: 2S+1N", "", "b 9f\n nop\n9:", 3),
    ("BL: 2S+1N", "", "bl 9f\n nop\n9:", 3),
    ("BX to ARM: 2S+1N", "adr r4, 9f", "bx r4\n nop\n9:", 3),
    ("SWI: 2S+1N, then the handler's MOVS PC, LR: 2S+1N", "", "swi 0", 6),
    ("condition failed (data processing): 1S", "cmp r0, r0", "addne r1, r1, r1", 1),
    ("condition failed (LDR, mid-block): 1S", "cmp r0, r0\n ldr r8, =0x40000000", "ldrne r0, [r8]\n add r1, r1, r1", 2),
    ("condition failed (MUL): 1S", "cmp r0, r0\n ldr r3, =0x12345678", "mulne r0, r1, r3\n add r1, r1, r1", 2),
    ("conditional branch not taken: 1S", "cmp r0, r0", "bne 9f\n nop\n9:", 1 + 1),
    ("conditional branch taken: 2S+1N", "cmp r0, r0", "beq 9f\n nop\n9:", 3),
    ("conditional LDR into PC taken: 2S+2N+1I", "cmp r0, r0\n ldr r8, =0x40000000\n adr r9, 9f\n str r9, [r8]",
     "ldreq pc, [r8]\n nop\n9:", 5),
    ("conditional LDR into PC not taken: 1S", "cmp r0, r0\n ldr r8, =0x40000000", "ldrne pc, [r8]\n nop\n9:", 1 + 1),
    ("literal load LDR Rd, [PC, #]: 1S+1N+1I", "", "ldr r0, 8f\n b 9f\n8: .word 5\n9:", 3 + 3),
]

MUL_ROWS = [
    # (mnemonic, Rs value, m, extra I beyond m)
    ("mul r0, r1, r3", 0x0000007F, 1, 0),
    ("mul r0, r1, r3", 0xFFFFFF80, 1, 0),  # bits 31..8 all one: m = 1 for the signed rule
    ("mul r0, r1, r3", 0x00001234, 2, 0),
    ("mul r0, r1, r3", 0xFFFF8000, 2, 0),
    ("mul r0, r1, r3", 0x00123456, 3, 0),
    ("mul r0, r1, r3", 0x12345678, 4, 0),
    ("mla r0, r1, r3, r2", 0x00001234, 2, 1),
    ("smull r0, r2, r1, r3", 0xFFFFFF80, 1, 1),
    ("umull r0, r2, r1, r3", 0xFFFFFF80, 4, 1),  # unsigned: all ones is four bytes
    ("umull r0, r2, r1, r3", 0x00000080, 1, 1),
    ("umull r0, r2, r1, r3", 0x00FF0000, 3, 1),
    ("smlal r0, r2, r1, r3", 0x00123456, 3, 2),
    ("umlal r0, r2, r1, r3", 0x12345678, 4, 2),
]

THUMB_ROWS = [
    ("Thumb ALU: 1S", "", "adds r0, r1, r2", 1),
    ("Thumb shift by register: 1S+1I", "", "lsls r0, r1", 2),
    ("Thumb LDR: 1S+1N+1I", "ldr r6, =0x40000000", "ldr r0, [r6, #4]", 3),
    ("Thumb LDRH register offset: 1S+1N+1I", "ldr r6, =0x40000000\n mov r5, #2", "ldrh r0, [r6, r5]", 3),
    ("Thumb STR: 2N", "ldr r6, =0x40000000", "str r0, [r6]", 2),
    ("Thumb STRB register offset: 2N", "ldr r6, =0x40000000\n mov r5, #1", "strb r0, [r6, r5]", 2),
    ("Thumb LDR PC-relative: 1S+1N+1I", "", "ldr r0, 8f\n b 9f\n .align 2\n8: .word 7\n9:", 3 + 3),
    ("Thumb PUSH of 4: 3S+2N", "ldr r6, =0x40000100\n mov sp, r6", "push {r4, r5, r6, lr}", 5),
    ("Thumb POP with PC, 4: 5S+2N+1I", "ldr r6, =0x40000100\n mov sp, r6", "adr r3, 9f\n adds r3, r3, #1\n push {r0, r1, r2, r3}\n pop {r4, r5, r6, pc}\n .align 2\n9:",
     1 + 1 + 5 + 8),
    ("Thumb LDMIA of 2: 2S+1N+1I", "ldr r6, =0x40000000", "ldmia r6!, {r0, r1}", 4),
    ("Thumb STMIA of 2: 1S+2N", "ldr r6, =0x40000000", "stmia r6!, {r0, r1}", 3),
    ("Thumb B: 2S+1N", "", "b 9f\n nop\n9:", 3),
    ("Thumb conditional branch taken: 2S+1N", "cmp r0, r0", "beq 9f\n nop\n9:", 3),
    ("Thumb conditional branch not taken: 1S", "cmp r0, r0", "bne 9f\n nop\n9:", 1 + 1),
    ("Thumb BL pair: 1S, then 2S+1N", "", "bl 9f\n nop\n9:", 4),
    ("Thumb BX: 2S+1N", "", "adr r0, 9f\n bx r0\n .arm\n .align 2\n9:\n adr r0, 8f + 1\n bx r0\n .thumb\n8:", 1 + 3 + 1 + 3),
    ("Thumb MOV PC, Rm (hi register): 2S+1N", "", "adr r0, 9f\n mov pc, r0\n nop\n .align 2\n9:", 1 + 3),
    ("Thumb MUL m=1: 1S+1I", "mov r2, #3", "muls r2, r1", 2),
]


@pytest.mark.parametrize("reference", [False, True], ids=["blocks", "reference"])
@pytest.mark.parametrize(("name", "setup", "body", "expected"), ARM_ROWS, ids=[r[0] for r in ARM_ROWS])
def test_arm_cycle_table(name: str, setup: str, body: str, expected: int, reference: bool) -> None:
    assert body_cycles(setup, body, reference=reference) == expected


@pytest.mark.parametrize("reference", [False, True], ids=["blocks", "reference"])
@pytest.mark.parametrize(("insn", "rs", "m", "extra"), MUL_ROWS, ids=[f"{r[0]} rs={r[1]:#x}" for r in MUL_ROWS])
def test_multiply_early_termination(insn: str, rs: int, m: int, extra: int, reference: bool) -> None:
    # MUL 1S+mI, MLA and xMULL 1S+(m+1)I, xMLAL 1S+(m+2)I
    assert body_cycles(f"ldr r3, =0x{rs:08X}\n mov r2, #0", insn, reference=reference) == 1 + m + extra


@pytest.mark.parametrize("reference", [False, True], ids=["blocks", "reference"])
@pytest.mark.parametrize(("name", "setup", "body", "expected"), THUMB_ROWS, ids=[r[0] for r in THUMB_ROWS])
def test_thumb_cycle_table(name: str, setup: str, body: str, expected: int, reference: bool) -> None:
    assert body_cycles(setup, body, thumb=True, reference=reference) == expected


def test_thumb_mul_takes_m_from_rd() -> None:
    """Thumb MUL Rd, Rm is the ARM MULS Rd, Rm, Rd: Rd's value is the multiplier operand."""
    assert body_cycles("ldr r1, =0x00123456\n mov r2, #1", "muls r1, r2", thumb=True) == 1 + 3
    assert body_cycles("ldr r1, =0x00000012\n ldr r2, =0x12345678", "muls r1, r2", thumb=True) == 1 + 1


LOOP = """
    mov r0, #0
    mov r1, #10
    ldr r3, =0x00012345
1:  add r0, r0, r1
    mul r2, r0, r3
    cmp r0, #40
    addgt r0, r0, #1
    subs r1, r1, #1
    bne 1b
"""


@pytest.mark.parametrize("ws", [(0, 0), (0, 3), (2, 3)])
def test_fast_path_agrees_with_reference_on_a_loop(ws: tuple[int, int]) -> None:
    fast = run_source(program("", LOOP, False), ws=ws)
    ref = run_source(program("", LOOP, False), reference=True, ws=ws)
    assert fast.reg(0) == ref.reg(0) == 10 + 9 + 8 + 7 + 6 + 5 + 4 + 3 + 2 + 1 + 5  # addgt passed 5 times (45, 50, 54, 57, 59)
    assert (fast.cycles, fast.instructions) == (ref.cycles, ref.instructions)


def test_flash_wait_states_by_hand() -> None:
    """MAM approximation: a block's first fetch non-sequential, the rest sequential, a
    literal load one more non-sequential read. With (S, N) wait states (1, 4),
    ``b 9f; nop; 9: add`` adds the B (3, fetched sequentially: +1) and the ADD, which now
    starts a block (1 + 4); the terminator after it is fetched sequentially in both runs."""
    assert body_cycles("", "b 9f\n nop\n9:\n add r0, r0, r0", ws=(1, 4)) == (3 + 1) + (1 + 4)
    # straight-line code: each instruction one sequential fetch
    assert body_cycles("", "add r0, r0, r0\n add r1, r1, r1", ws=(1, 4)) == 2 + 2
    # a literal load adds a non-sequential flash read
    assert body_cycles("", "ldr r0, =0x12345678", ws=(1, 4)) == 3 + 1 + 4


@pytest.mark.parametrize("precise", [False, True], ids=["block-stops", "precise-stops"])
@settings(max_examples=40, deadline=None)
@given(slices=st.lists(st.integers(1, 40), min_size=1, max_size=30))
def test_stopping_at_any_budget_resumes_exactly(slices: list[int], precise: bool) -> None:
    """Run the loop to its end in one call and in slices of arbitrary budgets (a block
    that would cross a budget runs only up to the instruction that reaches it): the same
    registers, cycles and instruction count at the end, nothing lost or counted twice."""
    image = assemble(program("", LOOP, False))
    whole = make_core(image, precise=precise)
    whole.run(10**6)
    core = make_core(image, precise=precise)
    i = 0
    while not STOPS[id(core)].writes:
        before = core.cycles
        core.run(core.cycles + slices[i % len(slices)])
        assert core.cycles > before
        i += 1
    # the final store dated to the same cycle (its data cycle), with the same registers
    assert STOPS[id(core)].seen == STOPS[id(whole)].seen
    assert STOPS[id(whole)].seen[0] == whole.cycles - 3 - 1  # the "b ." after it (3) is charged too


def test_a_block_crossing_the_budget_stops_inside_it_with_precise_stops() -> None:
    core = make_core(assemble(program("", LOOP, False)), precise=True)
    core.run(1)  # the reset branch (3 cycles)
    assert (core.pc, core.cycles) == (0x20, 3)
    # the next block is ten instructions (mov r7 (the assembler's form of ldr r7, =...), mov r0,
    # mov r1, ...): a budget 2 cycles on stops after the second, inside the block
    core.run(core.cycles + 2)
    assert (core.pc, core.cycles, core.instructions) == (0x28, 5, 3)


IRQ_PROG = """
    b 10f
    b .
    b .
    b .
    b .
    nop
    b 30f              @ IRQ
    b 40f              @ FIQ
10:
    ldr r7, =0x50000000
    ldr sp, =0x40001000        @ SVC stack
    msr cpsr_c, #0xD2          @ IRQ mode
    ldr sp, =0x40000800
    msr cpsr_c, #0xD1          @ FIQ mode
    ldr sp, =0x40000400
    mov r8, #0x88              @ banked in FIQ mode
    msr cpsr_c, #0x1F          @ System mode, IRQ and FIQ enabled
    mov r8, #0x11
    mov r0, #0
    str r0, [r7]               @ stop: the test raises the interrupt here
1:  add r0, r0, #1
    cmp r0, #5
    bne 1b
    str r0, [r7]
    b .
30: mrs r4, spsr
    mov r5, lr
    mov r6, sp
    subs pc, lr, #4
40: mrs r4, spsr            @ (R8-R14 are FIQ mode's own)
    mov r5, lr
    mov r6, r8
    subs pc, lr, #4
    .ltorg
"""


@pytest.mark.parametrize("kind", [IRQ, FIQ])
def test_interrupt_entry_banks_and_returns(kind: str) -> None:
    core = make_core(assemble(IRQ_PROG))
    core.run(10**6)
    stopped_pc = core.pc
    cpsr = core.cpsr
    assert cpsr & 0x1F == 0x1F
    before = core.cycles
    assert core.enter_exception(kind) == 3
    assert core.cycles == before + 3
    assert core.mode == kind
    assert core.cpsr & 0x80 and (bool(core.cpsr & 0x40) == (kind == FIQ))
    core.run(10**6)
    if kind == IRQ:
        assert core.reg(4) == cpsr and core.reg(5) == stopped_pc + 4 and core.reg(6) == 0x40000800
    else:
        assert core.reg(4) == cpsr and core.reg(5) == stopped_pc + 4 and core.reg(6) == 0x88
    assert core.reg(0) == 5 and core.reg(8) == 0x11  # the loop completed; System mode's R8 untouched
    assert core.cpsr & 0x1F == 0x1F and not core.cpsr & 0xC0


def test_interrupt_entry_from_thumb_returns_to_thumb() -> None:
    src = VECTORS.replace("subs pc, lr, #4    @ IRQ: return", "b 30f") + """
    ldr sp, =0x40001000
    msr cpsr_c, #0xD2
    ldr sp, =0x40000800
    msr cpsr_c, #0x13
""" + TO_THUMB + """
    str r0, [r7]
    b 1f
1:  movs r1, #1
    adds r1, r1, #1
    str r0, [r7]
    b .
    .align 2
    .ltorg
    .arm
30: mov r5, lr
    subs pc, lr, #4
    .ltorg
"""
    core = make_core(assemble(src))
    core.run(10**6)
    assert core.thumb
    pc = core.pc
    core.enter_exception(IRQ)
    assert not core.thumb
    core.run(10**6)
    assert core.reg(5) == pc + 4 and core.reg(1) == 2 and core.thumb


FAULTS = [
    ("undefined (an ARMv5 CLZ)", "clz r0, r1", "armv5te", UndefinedInstructionFault, r"undefined instruction at pc 0x[0-9A-F]{8} \(arm, svc mode\).*clz r0, r1.*CLZ \(ARMv5\)"),
    ("data abort (a load from unmapped memory)", "ldr r8, =0x20000000\n ldr r0, [r8]", "armv4t", DataAbortFault, r"data abort .*load from unmapped address 0x20000000"),
    ("write to flash", "mov r8, #0x100\n str r0, [r8]", "armv4t", FlashWriteFault, r"write to flash .*store to flash address 0x00000100"),
    ("prefetch abort (a jump to unmapped memory)", "ldr r8, =0x10000000\n bx r8", "armv4t", PrefetchAbortFault, r"prefetch abort at pc 0x10000000 .*fetch from unmapped address 0x10000000"),
]


@pytest.mark.parametrize(("name", "body", "march", "cls", "pattern"), FAULTS, ids=[f[0] for f in FAULTS])
def test_bad_firmware_faults_name_pc_mode_and_cycle(name: str, body: str, march: str, cls: type, pattern: str) -> None:
    core = make_core(assemble(program("", body, False), march=march))
    with pytest.raises(cls, match=pattern) as info:
        core.run(10**6)
    fault = info.value
    assert isinstance(fault, Arm7Fault) and isinstance(fault, HardwareError) and isinstance(fault, RuntimeError)
    assert fault.mode == "svc" and fault.state == "arm" and fault.cycle > 0
    assert "cycle" in str(fault)


class _Broken(Exception):
    pass


class RaisingDevice:
    """A device whose read fails as a peripheral model with a bug would."""

    def read(self, offset: int, size: int) -> int:
        raise _Broken(f"read at +0x{offset:X}")

    def write(self, offset: int, size: int, value: int) -> None:
        raise _Broken(f"write of 0x{value:X} at +0x{offset:X}")


@pytest.mark.parametrize("access", ["ldr r0, [r7]", "str r0, [r7]"])
def test_an_exception_inside_a_device_access_ends_the_run_with_it(access: str) -> None:
    """MMIO callbacks sit straight on the C library (they must not raise into ctypes): the
    error stops the emulation and run() raises it, the first one, unchanged."""
    core = Arm7Core()
    core.map_flash(0, 0x80000, assemble(VECTORS + f"ldr r7, =0xE0001000\n {access}\n b .\n .ltorg\n"))
    core.map_ram(SRAM, 0x8000)
    core.map_mmio(0xE0001000, 0x1000, RaisingDevice())
    core.reset()
    with pytest.raises(_Broken, match="at \\+0x0"):
        core.run(10**6)

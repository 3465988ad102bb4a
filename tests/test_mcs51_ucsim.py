"""The MCS-51 core against an independent simulator: ucsim's s51 (Debian package sdcc-ucsim).

Programs from tests/mcs51_support.py run to a halt point on both; the final internal RAM,
the SFRs, PC, the machine-cycle count and a log the programs write to XRAM after every
tested instruction (DPTR, PSW, A, B, R0..R7, SP, and timer 2 as a free-running cycle
counter) must be equal byte for byte. The log makes every intermediate result and every
block's cycle count part of the comparison, not only the final state.

Where s51 and the manual disagree the core follows the manual and these programs stay out
of the disagreement (see the package docstring): interrupt response (s51 vectors an interrupt
one machine cycle earlier than the manual's minimum of three), timer 1 while timer 0 is in
mode 3 (s51 gates it with TR1 and lets it set TF1), and reads inside multi-cycle instructions
of a timer that is counting (the programs read counters with 1-cycle instructions).
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from mcs51_support import LOG_BASE, S51, ihex, opcode_sweep, run_core, run_s51, timer_program
from emulator.hw.mcs51 import Mcs51, load_ihex, ops

# every test here on both fast loops, compiled and pure-Python (conftest.mcs51_backend)
pytestmark = pytest.mark.usefixtures("mcs51_backend")

needs_s51 = pytest.mark.skipif(S51 is None, reason="ucsim's s51 is not installed (Debian package sdcc-ucsim)")


def log_length(core) -> int:
    ptr = core.read_iram(0x7E, 2)
    return (ptr[1] << 8 | ptr[0]) - LOG_BASE


def compare(tmp_path, segments, end, name):
    path = tmp_path / f"{name}.ihx"
    path.write_text(ihex(segments))
    core, mine = run_core(segments, end, 0xE000)
    n = log_length(core)
    assert n > 0
    mine.xlog = mine.xlog[:n]
    ref = run_s51(path, end, n)
    assert (mine.pc, mine.cycles) == (ref.pc, ref.cycles)
    diff_iram = [(hex(i), mine.iram[i], ref.iram[i]) for i in range(256) if mine.iram[i] != ref.iram[i]]
    assert not diff_iram
    assert mine.sfr == ref.sfr
    if mine.xlog != ref.xlog:
        i = next(k for k in range(n) if mine.xlog[k] != ref.xlog[k])
        pytest.fail(f"log differs first in block {i // 16}, byte {i % 16}: "
                    f"core {mine.xlog[i]:#04x}, s51 {ref.xlog[i]:#04x}")
    return core, mine


@needs_s51
def test_every_opcode_with_flag_edges_matches_s51(tmp_path):
    segs, end = opcode_sweep(seed=1, variants=2)
    core, mine = compare(tmp_path, segs, end, "sweep1")
    # the log saw every arithmetic flag both set and clear (the edges were exercised)
    psws = {mine.xlog[i + 2] for i in range(0, len(mine.xlog), 16)}
    for bit in (0x80, 0x40, 0x04, 0x01):
        assert any(p & bit for p in psws) and any(not p & bit for p in psws)


@needs_s51
@pytest.mark.parametrize("seed", [1, 2])
def test_timers_0_1_2_in_every_mode_match_s51(tmp_path, seed):
    segs, end = timer_program(seed)
    core, _ = compare(tmp_path, segs, end, f"timers{seed}")
    assert core.wait_skipped_cycles > core.cycle // 2          # the waits were skipped, not stepped


@needs_s51
@pytest.mark.slow
@pytest.mark.parametrize("seed", range(2, 12))
def test_more_opcode_sweeps_match_s51(tmp_path, seed):
    segs, end = opcode_sweep(seed=seed, variants=3)
    compare(tmp_path, segs, end, f"sweep{seed}")


@needs_s51
@pytest.mark.slow
@pytest.mark.parametrize("seed", range(3, 23))
def test_more_timer_programs_match_s51(tmp_path, seed):
    segs, end = timer_program(seed)
    compare(tmp_path, segs, end, f"timers{seed}")


def test_the_checked_programs_execute_every_defined_opcode():
    """Coverage of the default comparison: step the compared sweep, record the opcodes executed
    (stopping once all 255 are seen: the sweep's first pass covers them)."""
    want = set(range(256)) - {0xA5}
    seen: set[int] = set()
    segs, end = opcode_sweep(seed=1, variants=2)
    c = Mcs51(xram_size=0x10000)
    c.load(segs)
    code = c.read_code(0, 0x10000)
    while c.pc != end and seen != want:
        seen.add(code[c.pc])
        c.step()
    missing = sorted(want - seen)
    assert not missing, [f"0x{m:02X} {ops.MNEMONIC[m]}" for m in missing]


# --------------------------------------------------------------------------- an SDCC program
DATA = Path(__file__).resolve().parent / "data" / "mcs51"
SDCC = shutil.which("sdcc")
TABLE = b"123456789 the quick brown fox jumps over the lazy dog"


def _arith_core() -> Mcs51:
    c = Mcs51()
    c.load(load_ihex(DATA / "arith.ihx"))
    r = c.run(10**6)
    assert r.status == "wait"                        # its final while (1); is an SJMP $
    return c


def test_sdcc_program_computes_what_c_says():
    """Addresses from SDCC's map of the committed image; values computed here in Python."""
    c = _arith_core()
    ram = c.read_iram()
    i32 = lambda a: int.from_bytes(ram[a:a + 4], "little", signed=True)   # noqa: E731
    assert int.from_bytes(ram[0x21:0x23], "little") == 0x29B1            # CRC-16/CCITT-FALSE check
    assert list(ram[0x23:0x33]) == sorted(TABLE[(i * 7 + 3) % len(TABLE)] for i in range(16))
    prod = -123456 * 789
    assert (i32(0x33), i32(0x37), i32(0x3B)) == (prod, -97406, -784)      # C truncates toward zero
    assert int.from_bytes(ram[0x3F:0x43], "little") == 4_000_000_000 // 12345
    assert ram[0x43:0x4A] == b"-97406\0"
    assert ram[0x4F] == 0x5A
    assert [int.from_bytes(ram[0x50 + 2 * i:0x52 + 2 * i], "little", signed=True) for i in range(4)] == \
        [-3000, 500, 1000, -1500]


@needs_s51
def test_sdcc_program_matches_s51():
    c = _arith_core()
    end = c.pc
    _, mine = run_core(load_ihex(DATA / "arith.ihx"), end, 1)
    ref = run_s51(DATA / "arith.ihx", end, 1)
    assert (mine.pc, mine.cycles) == (ref.pc, ref.cycles)
    assert mine.iram == ref.iram and mine.sfr == ref.sfr


@pytest.mark.skipif(SDCC is None, reason="sdcc is not installed")
def test_committed_sdcc_image_is_what_sdcc_builds(tmp_path):
    src = tmp_path / "arith.c"
    src.write_bytes((DATA / "arith.c").read_bytes())
    subprocess.run([SDCC, "-mmcs51", "--model-small", "--std-c11", "arith.c"], cwd=tmp_path, check=True,
                   capture_output=True, timeout=120)
    assert (tmp_path / "arith.ihx").read_bytes() == (DATA / "arith.ihx").read_bytes()

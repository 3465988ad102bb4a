"""The LPC2368 on the kernel: a C test firmware (tests/data/arm7/soc, built by its build.sh)
sets the PLL to 60 MHz from the 12 MHz crystal, echoes UART0 bytes (+1) in an IRQ, captures
PPS edges on CAP1.0 in the FIQ and idles; the checks are computed from the register values
the firmware writes."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import pytest

from emulator.hw.arm7.errors import Arm7ImageError, PeripheralFault, UnsupportedInstructionError
from emulator.hw.arm7.image import check_instructions, load_elf
from emulator.hw.lines import DigitalLine
from emulator.hw.lpc23xx.soc import LPC2368_MAP, Lpc2368
from emulator.hw.uart import FrameFormat, UartReceiver, UartTransmitter, Wire, lpc_baud
from emulator.sim.clock import QuartzClock, ideal_clock
from emulator.sim.kernel import Kernel
from tests.arm7_asm import assemble

# every test here on both cycle hooks, compiled and Python (conftest.arm7_backend)
pytestmark = pytest.mark.usefixtures("arm7_backend")

ELF = Path(__file__).resolve().parent / "data" / "arm7" / "soc" / "soc.elf"
PS = 10**12


def build(ppm: float = 0.0):
    k = Kernel()
    xtal = QuartzClock("nav", 12_000_000, offset_ppm=ppm)
    soc = Lpc2368(k, xtal, load_elf(ELF, LPC2368_MAP))
    out, inp = Wire("u0.out"), Wire("u0.in")
    soc.uarts[0].attach(out, inp)
    # the far end: 15 MHz PCLK nominal (60 MHz / 4), DL 98, on an ideal clock
    far = lpc_baud(ideal_clock("far", 15_000_000), 98)
    got: list[tuple[int, int]] = []
    UartReceiver(k, far, FrameFormat(), out, lambda t, b, f: got.append((t, b)), "far.rx")
    host = UartTransmitter(k, far, FrameFormat(), inp, "far.tx")
    pps = DigitalLine("pps")
    soc.attach_pps(pps)
    return k, soc, got, host, pps


def test_firmware_runs_pll_uart_capture_and_idle() -> None:
    k, soc, got, host, pps = build()
    for i in range(1, 4):
        k.schedule(i * PS // 10, pps.set, i * PS // 10, 1)
        k.schedule(i * PS // 10 + PS // 100, pps.set, i * PS // 10 + PS // 100, 0)
    k.schedule(PS // 20, host.write_bytes, b"ab")
    soc.start()
    k.run(until=PS // 2)
    assert soc.cclk_hz() == 60_000_000  # 12 MHz x 2 x 15 / 1 / (5 + 1)
    assert soc.core.flash_wait_states == (0, 2)  # MAMCR 2, MAMTIM 3
    assert bytes(b for _, b in got) == b"OKbc"
    # the echo's characters follow each other back to back at 16 x 98 PCLK cycles per bit
    bit_ps = Fraction(16 * 98 * PS, 15_000_000)
    assert got[1][0] - got[0][0] == pytest.approx(float(10 * bit_ps), abs=2e5)
    mem = soc.core.read_memory(0x40000004, 4 * 9)
    n = int.from_bytes(mem[:4], "little")
    caps = [int.from_bytes(mem[4 + 4 * i : 8 + 4 * i], "little") for i in range(3)]
    assert n == 3
    # TIMER1 counts PCLK = 15 MHz with PR = 0: 0.1 s between PPS edges is 1 500 000 counts
    assert caps[1] - caps[0] == 1_500_000 and caps[2] - caps[1] == 1_500_000
    st = soc.stats()
    assert set(st["irq_latency_cycles"]) == {"timer1", "uart0"}
    assert 3 <= st["irq_latency_cycles"]["timer1"]["min"] <= st["irq_latency_cycles"]["timer1"]["max"] < 200
    assert st["idle_fraction"] > 0.99
    assert st["markers"]["time_update"]["count"] == 1 and st["markers"]["time_update"]["max"] > 100
    # from the end of SRAM: the System stack starts 0x400 below it, main uses a few words
    assert 0x400 < st["stack_max_bytes"] < 0x480


def test_a_drifting_crystal_moves_the_capture_counts() -> None:
    k, soc, got, host, pps = build(ppm=50.0)
    for i in (1, 2):
        k.schedule(i * PS // 10, pps.set, i * PS // 10, 1)
        k.schedule(i * PS // 10 + PS // 100, pps.set, i * PS // 10 + PS // 100, 0)
    soc.start()
    k.run(until=PS * 3 // 10)
    mem = soc.core.read_memory(0x40000008, 8)
    c0, c1 = int.from_bytes(mem[:4], "little"), int.from_bytes(mem[4:], "little")
    assert c1 - c0 == pytest.approx(1_500_000 * (1 + 50e-6), abs=1)


def test_an_armv5_instruction_is_refused_at_load_naming_the_address(tmp_path: Path) -> None:
    src = ".arm\n$a:\n mov r0, #1\n clz r1, r0\n"
    code = assemble(" mov r0, #1\n clz r1, r0\n b .\n", march="armv5te")
    from emulator.hw.arm7.image import Image

    img = Image("fw.elf", 0, [(0, code)], [(0, len(code), "arm")], True)
    with pytest.raises(UnsupportedInstructionError, match=r"fw.elf: 0x00000004: clz r1, r0 \(e16f1f10\) is CLZ \(ARMv5\)"):
        check_instructions(img)
    assert src


@pytest.mark.parametrize(
    ("content", "pattern"),
    [
        (None, r"no such firmware image"),
        (b"hello", r"not an ELF file"),
        (b"\x7fELF\x01\x01\x01" + b"\0" * 9, r"malformed ELF"),
    ],
)
def test_bad_elf_files_are_one_line_errors(tmp_path: Path, content: bytes | None, pattern: str) -> None:
    p = tmp_path / "x.elf"
    if content is not None:
        p.write_bytes(content)
    with pytest.raises(Arm7ImageError, match=pattern) as info:
        load_elf(p, LPC2368_MAP)
    assert "\n" not in str(info.value) and isinstance(info.value, ValueError)


def test_an_elf_for_another_architecture_is_refused() -> None:
    import sys

    with pytest.raises(Arm7ImageError, match=r"not for ARM"):
        load_elf(sys.executable, LPC2368_MAP)


def test_a_section_outside_the_memory_map_is_refused() -> None:
    small = [r for r in LPC2368_MAP if r.name != "SRAM"]
    with pytest.raises(Arm7ImageError, match=r"section \.bss .* outside the memory map"):
        load_elf(ELF, small)


def test_the_bundled_test_image_passes_the_instruction_check() -> None:
    img = load_elf(ELF, LPC2368_MAP)
    assert img.mapping_symbols and check_instructions(img) > 100


def test_an_unmodelled_peripheral_is_a_fault_naming_it() -> None:
    code = assemble(" ldr r0, =0xE0034000\n ldr r1, [r0]\n b .\n")
    from emulator.hw.arm7.image import Image

    k = Kernel()
    soc = Lpc2368(k, QuartzClock("nav", 12_000_000), Image("t", 0, [(0, code)]))
    soc.start()
    with pytest.raises(PeripheralFault, match=r"no model of the APB peripheral at 0xE0034000"):
        k.run(until=PS // 1000)


# --------------------------------------------------------------------------- registers, driven directly


def bare() -> tuple[Kernel, Lpc2368]:
    k = Kernel()
    return k, Lpc2368(k, QuartzClock("nav", 12_000_000))


@pytest.mark.parametrize(("mamcr", "mamtim", "ws"), [(0, 4, (3, 3)), (1, 3, (0, 2)), (2, 3, (0, 2)), (2, 1, (0, 0))])
def test_mam_modes_set_the_flash_wait_states(mamcr: int, mamtim: int, ws: tuple[int, int]) -> None:
    _, soc = bare()
    soc.scb.write32(0x004, mamtim, 0xFFFFFFFF)
    soc.scb.write32(0x000, mamcr, 0xFFFFFFFF)
    assert soc.core.flash_wait_states == ws


def test_vic_vectaddress_protocol_priorities_and_fiq() -> None:
    _, soc = bare()
    vic = soc.vic
    vic.write32(0x100 + 4 * 6, 0x1000, M := 0xFFFFFFFF)
    vic.write32(0x100 + 4 * 7, 0x2000, M)
    vic.write32(0x200 + 4 * 6, 2, M)
    vic.write32(0x200 + 4 * 7, 1, M)
    vic.write32(0x010, (1 << 5) | (1 << 6) | (1 << 7), M)
    vic.write32(0x00C, 1 << 5, M)  # channel 5 is FIQ
    vic.set_line(6, True)
    vic.set_line(7, True)
    assert vic.read32(0x000) == (1 << 6) | (1 << 7) and not vic.fiq_pending()
    assert vic.read32(0xF00) == 0x2000  # priority 1 beats priority 2
    assert not vic.irq_pending()  # priority 1 in service masks priority 2 and lower
    vic.set_line(7, False)
    vic.write32(0xF00, 0, M)  # end of service
    assert vic.irq_pending() and vic.read32(0xF00) == 0x1000
    vic.set_line(5, True)
    assert vic.fiq_pending() and vic.fiq_source() == 5 and vic.read32(0x004) == 1 << 5
    vic.write32(0x014, 1 << 5, M)
    assert not vic.fiq_pending()


def test_timer_match_interrupt_reset_and_stop() -> None:
    k, soc = bare()
    t = soc.timers[0]
    M = 0xFFFFFFFF
    t.write32(0x0C, 3, M)  # PR = 3: a tick every 4 PCLK (IRC 4 MHz / 4 = 1 MHz PCLK): 4 us
    t.write32(0x18, 9, M)  # MR0 = 9
    t.write32(0x14, 0b011, M)  # MR0: interrupt and reset
    t.write32(0x1C, 1000, M)  # MR1
    t.write32(0x14, 0b011 | 0b101 << 3, M)  # MR1: interrupt and stop (never reached: MR0 resets)
    t.write32(0x04, 1, M)
    soc.vic.write32(0x010, 1 << 4, M)
    k.run(until=39 * 10**6)  # TC = 9 at 36 us: the match
    assert t.read32(0x00) == 1 and soc.vic.raw & (1 << 4)
    k.run(until=41 * 10**6)
    assert t.read32(0x08) == 0  # reset on the tick after the match (period MR0 + 1 ticks)
    t.write32(0x00, 1, M)
    assert not soc.vic.raw & (1 << 4)
    k.run(until=80 * 10**6 - 1)  # next match at 40 + 36 us
    assert t.read32(0x00) == 1


def test_pll_out_of_range_and_early_connect_are_refused() -> None:
    from emulator.hw.arm7.core import MmioRefused

    _, soc = bare()
    scb, M = soc.scb, 0xFFFFFFFF
    soc.scb.write32(0x1A0, 0x20, M)
    scb.write32(0x10C, 1, M)
    scb.write32(0x084, 5 - 1, M)  # M = 5: Fcco = 120 MHz
    scb.write32(0x080, 1, M)
    scb.write32(0x08C, 0xAA, M)
    with pytest.raises(MmioRefused, match=r"M = 5, N = 1: Fcco 120.000 MHz is outside 275..550 MHz"):
        scb.write32(0x08C, 0x55, M)
    scb.write32(0x084, 15 - 1, M)
    for v in (0xAA, 0x55):
        scb.write32(0x08C, v, M)
    assert scb.read32(0x088) & (1 << 24) and not scb.read32(0x088) & (1 << 26)  # enabled, not locked yet
    scb.write32(0x080, 3, M)
    scb.write32(0x08C, 0xAA, M)
    with pytest.raises(MmioRefused, match=r"before PLLSTAT PLOCK"):
        scb.write32(0x08C, 0x55, M)


def test_a_free_running_timer_keeps_its_matches_across_the_32_bit_wrap() -> None:
    """TC wraps every 2^32 ticks (71.6 s at PCLK 60 MHz with PR = 0, as the nav firmware's
    TIMER1 runs). Two matches without reset: after the first wrap each must still come when
    TC equals it, 2^32 ticks after the last time. Counting the ticks since the anchor modulo
    2^32 put the next match in the past, and the timer matched in a loop at one instant."""
    k, soc = bare()
    t = soc.timers[0]
    M = 0xFFFFFFFF
    us = 10**6  # PCLK 1 MHz (IRC 4 MHz / 4), PR = 0: a tick every microsecond
    t.write32(0x18, 1000, M)  # MR0 = 1000: interrupt
    t.write32(0x1C, 2000, M)  # MR1 = 2000: interrupt
    t.write32(0x14, 0b001 | 0b001 << 3, M)
    t.write32(0x04, 1, M)
    wrap = (1 << 32) * us
    for lap in range(3):
        base = lap * wrap
        for n, mr in ((0, 1000), (1, 2000)):
            k.run(until=base + mr * us - 1)
            assert not t.read32(0x00) & (1 << n), (lap, n)
            k.run(until=base + mr * us + us // 2)
            assert t.read32(0x00) == 1 << n, (lap, n)
            assert t.read32(0x08) == mr  # TC as it counts, modulo 2^32
            t.write32(0x00, 1 << n, M)

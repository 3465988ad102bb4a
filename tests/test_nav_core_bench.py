"""nav.firmware = "bundled": the navigation firmware (firmware/images/nav.elf) on the ARM7
core inside the bench, against the Python model on the same scenario and seed.

What must agree (issue 20's checks, the ones that hold): the start character's instants
within 5 us, every InertialSet host message with the same sequence, cycle, set index and
flags, and the host stream carrying NavSolution frames. The 20 s, 120 s and sync_drift
comparisons are slow.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from emulator.bench import Bench
from emulator.cli import main
from emulator.errors import FirmwareImageError
from emulator.config.scenario import load_scenario
from protocol import host as hp

DATA = Path(__file__).resolve().parent / "data" / "arm7"
PS = 10**12


def run(name: str, firmware: str, *overrides: str):
    s = load_scenario(name, [f"nav.firmware={firmware}", *overrides])
    b = Bench(s)
    msgs: list = []
    starts: list[int] = []
    dec = hp.HostFrameDecoder()
    b.host_wire.listeners.append(lambda fr: msgs.extend(dec.feed(bytes((fr.byte,)))))
    b.down_wire.listeners.append(lambda fr: starts.append(fr.start_ps) if fr.byte == 0x53 else None)
    b.start()
    b.run()
    return b, msgs, starts


def binomial_upper(n: int, p: float, alpha: float) -> int:
    """The smallest k with P(X > k) < alpha for X ~ Binomial(n, p)."""
    from math import comb

    tail = 1.0
    for k in range(n + 1):
        tail -= comb(n, k) * p**k * (1 - p) ** (n - k)
        if tail < alpha:
            return k
    return n


def test_binomial_upper_against_hand_values() -> None:
    assert binomial_upper(10, 0.5, 0.5) == 5  # P(X > 5) = 0.377, P(X > 4) = 0.623
    assert binomial_upper(1, 0.5, 0.6) == 0 and binomial_upper(1, 0.5, 0.4) == 1
    assert 28 <= binomial_upper(120, 120 / 1041.2, 1e-6) <= 36


def compare(name: str, *overrides: str, strict: bool = True) -> tuple[list, list, Bench]:
    """``strict``: every start character within 5 us of the model's. Otherwise a start may
    also be exactly one bit later: the C FIQ handler writes U1THR about 150 cycles after
    the edge (2.5 us), the model 30 cycles (0.5 us), and the character starts on the next
    bit boundary of the UART's baud clock, so when one falls between the two writes the
    core's start is one bit (17.36 us at 57624 baud) later."""
    bm, mm, sm = run(name, "model", *overrides)
    bb, mb, sb = run(name, "bundled", *overrides)
    end = bm.duration_ps - PS // 1000  # an edge at the very end: the model answers within it, the core after
    sm = [t for t in sm if t < end]
    sb = [t for t in sb if t < end]
    assert len(sm) == len(sb) > 0
    bit_ps = float(bm.nav_link_tx.baud.bit_time_ps())
    if strict:
        assert max(abs(a - b) for a, b in zip(sm, sb)) <= 5 * 10**6  # +-5 us
    else:
        later = [b - a for a, b in zip(sm, sb) if abs(b - a) > 5 * 10**6]
        # one bit: 16 x DL x (1 + DIVADDVAL / MULVAL) = 1041.2 PCLK cycles, its ticks on whole
        # cycles, so 1041 or 1042 of them (17.350 or 17.367 us): within one cycle of nominal
        pclk_ps = 10**12 / float(bb.nav_core.soc.pclk("uart1").nominal_hz)
        assert all(abs(d - bit_ps) <= pclk_ps for d in later), later
        # how many: a start is late when the baud clock's bit boundary falls between the two
        # writes, 150 - 30 = 120 CCLK cycles (2.0 us) apart, of a bit of 1041.2 PCLK = CCLK
        # cycles. With the edges' phase uniform over the bit, the count is binomial with
        # p = 120 / 1041.2; the bound is its upper 1e-6 tail (13.8 expected of 120 starts)
        p = 120 / 1041.2
        assert len(later) <= binomial_upper(len(sm), p, 1e-6), (len(later), len(sm))
    sets_m = [(m.sequence, m.cycle, m.set_index, m.flags) for m in mm if isinstance(m, hp.InertialSet)]
    sets_b = [(m.sequence, m.cycle, m.set_index, m.flags) for m in mb if isinstance(m, hp.InertialSet)]
    assert sets_m == sets_b and sets_m
    return mm, mb, bb


def test_bundled_against_model_short_drive() -> None:
    """6 s of stadium_paper, the car driving off after 1 s so the filter reports."""
    mm, mb, bb = compare("stadium_paper", "run.duration_s=6", "vehicle.start_delay_s=1")
    sol_b = [m for m in mb if isinstance(m, hp.NavSolution)]
    sol_m = [m for m in mm if isinstance(m, hp.NavSolution)]
    # the filter starts on the first fix at speed; the core reports as many solutions as the model
    assert len(sol_b) >= 5 and abs(len(sol_b) - len(sol_m)) <= 1
    assert bb.sync.sets_total == 60  # the host stream's assigned times joined with the truth
    st = bb.nav_core.nav_cpu_summary()
    assert st["executed"] == "instructions" and st["instructions"] > 10**5
    assert st["cycles"] == 6 * 60_000_000  # CCLK 60 MHz from the 12 MHz crystal, nominal clocks
    assert 0.5 < st["idle_fraction"] < 1
    assert {"timer1", "uart0", "uart1", "uart2"} <= set(st["irq_latency_cycles"])
    assert st["ekf_cycles_per_step"]["max"] > 0 and st["stack_max_bytes"] > 0


@pytest.mark.slow
def test_bundled_against_model_stadium_20s() -> None:
    compare("stadium_paper", "run.duration_s=20", strict=False)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["stadium_paper", "sync_drift"])
def test_bundled_against_model_120s(name: str) -> None:
    compare(name, "run.duration_s=120", strict=False)


def test_run_summary_with_the_core(tmp_path: Path) -> None:
    out = tmp_path / "r"
    assert main(["run", "stadium_paper", "--firmware", "nav=bundled", "--set", "run.duration_s=2",
                 "--out", str(out), "--quiet", "--no-plots"]) == 0
    s = json.loads((out / "summary.json").read_text())
    nc = s["nav_cpu"]
    assert s["status"] == "complete" and nc["executed"] == "instructions"
    assert nc["cycles"] == 2 * 60_000_000 and nc["instructions"] > 0
    assert s["sync"]["sets_total"] == 20


def test_link_counters_are_the_firmwares_own_and_agree_with_the_model(tmp_path: Path) -> None:
    """link_noise (CRC failures, framing errors, lost sets): the summary's link and sync
    counters and the per-second link_cpu columns with the navigation firmware on its core
    (its nav_counters read from RAM by the ELF's DWARF, UART1's receiver) equal the model's
    on the same seed, second by second; none is null."""
    got = {}
    for nav in ("model", "bundled"):
        out = tmp_path / nav
        assert main(["run", "link_noise", "--firmware", f"nav={nav}", "--set", "run.duration_s=12",
                     "--out", str(out), "--quiet", "--no-plots"]) == 0
        s = json.loads((out / "summary.json").read_text())
        rows = (out / "timeseries" / "link_cpu.csv").read_text().splitlines()
        got[nav] = (s["link"], {k: s["sync"][k] for k in ("sets_total", "sets_lost", "sets_duplicated")},
                    s["gps"]["nmea_sentences"], s["gps"]["nmea_rejected"], [r.split(",")[:6] for r in rows])
    link, sync, _, _, per_second = got["bundled"]
    assert link["frames_crc_failed"] > 0 and link["framing_errors"] > 0 and sync["sets_lost"] > 0
    assert None not in link.values() and None not in sync.values()
    assert got["bundled"] == got["model"]
    assert len(per_second) == 13 and "" not in sum(per_second, [])


def test_counters_layout_needs_the_symbol_and_the_dwarf(tmp_path: Path) -> None:
    import shutil
    import subprocess

    from emulator.firmware import bundled_image_path, load_nav_image
    from emulator.nav_board import _counters_layout

    elf = bundled_image_path("nav", ".elf")
    nav = load_nav_image("bundled").symbols["nav"]
    address, size, fields = _counters_layout(str(elf), nav)
    assert size == 13 * 4 and list(fields)[:4] == ["sets_received", "sets_lost", "sets_duplicated", "frames_crc_failed"]
    assert fields["sets_lost"] == 4 and nav < address < nav + 0x200 and 0x40000000 <= address < 0x40008000
    junk = tmp_path / "junk.elf"
    junk.write_bytes(b"\x7fELF" + bytes(60))
    assert _counters_layout(str(junk), nav) is None and _counters_layout(str(tmp_path / "none.elf"), nav) is None
    strip = shutil.which("arm-none-eabi-strip")
    if strip is None:
        pytest.skip("arm-none-eabi-strip (gcc-arm-none-eabi) is not installed: the stripped case is not checked")
    stripped = tmp_path / "stripped.elf"
    subprocess.run([strip, "-g", "-o", str(stripped), str(elf)], check=True)
    assert _counters_layout(str(stripped), nav) is None


def test_a_firmware_fault_ends_the_run_with_status_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r"
    code = main(["run", "stadium_paper", "--firmware", f"nav={DATA / 'fault' / 'fault.elf'}", "--set",
                 "run.duration_s=1", "--out", str(out), "--quiet", "--no-plots"])
    assert code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "data abort at pc 0x00000004 (arm, svc mode)" in err[0]
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "error" and s["error"]["board"] == "nav" and s["error"]["pc"] == "0x00000004"


@pytest.mark.parametrize(
    ("image", "pattern"),
    [
        ("missing.elf", r"missing\.elf: no such file"),
        ("v5.elf", r"v5\.elf: 0x00000004: clz r1, r0 \(e16f1f10\) is CLZ \(ARMv5\), which the ARM7TDMI"),
        ("../soc/main.c", r"not an ELF file"),
    ],
)
def test_bad_nav_images_are_one_line_exit_2(image: str, pattern: str, capsys: pytest.CaptureFixture[str]) -> None:
    path = DATA / "fault" / image
    with pytest.raises(FirmwareImageError, match=pattern):
        load_scenario("stadium_paper", [f"nav.firmware={path}"])
    code = main(["run", "stadium_paper", "--firmware", f"nav={path}", "--quiet", "--no-plots"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1


# --------------------------------------------------------------------------- fuzz

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from emulator.firmware import load_nav_image  # noqa: E402
from emulator.hw.lpc23xx.soc import Lpc2368  # noqa: E402
from emulator.hw.uart import FrameFormat, UartTransmitter, Wire, lpc_baud  # noqa: E402
from emulator.sim.clock import QuartzClock, ideal_clock  # noqa: E402
from emulator.sim.kernel import Kernel  # noqa: E402

_IMAGE = load_nav_image("bundled")
# the image's default divisors (docs/firmware_nav.md) at PCLK = 60 MHz: (DL, DIVADDVAL, MULVAL)
_DIVISORS = {0: (279, 2, 5), 1: (47, 5, 13), 2: (19, 5, 7)}


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from([0, 1, 2]), st.binary(min_size=1, max_size=40),
                          st.integers(0, 50_000)), min_size=1, max_size=4))
def test_arbitrary_bytes_into_every_uart_never_crash(bursts: list[tuple[int, bytes, int]]) -> None:
    k = Kernel()
    soc = Lpc2368(k, QuartzClock("nav", 12_000_000), _IMAGE, check=False)
    pclk = ideal_clock("far", 60_000_000)
    txs = {}
    for n, (dl, da, mu) in _DIVISORS.items():
        wire = Wire(f"in{n}")
        soc.uarts[n].attach(Wire(f"out{n}"), wire)
        txs[n] = UartTransmitter(k, lpc_baud(pclk, dl, da, mu), FrameFormat(), wire, f"far{n}")
    for n, data, at_us in bursts:
        k.schedule(at_us * 10**6, txs[n].write_bytes, data)
    soc.start(booted=True)
    k.run(until=PS // 10)
    assert soc.fault is None
    assert soc.core.instructions > 0

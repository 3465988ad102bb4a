"""The C firmware on the MCS-51 core against the Python model of the same firmware.

* constant analog input, ADC noise off: every frame identical (codes, sequence, flags);
* stadium_paper: the same sequence numbers and flags, each set's true sampling instant
  within ±20 µs of the model's, start latency inside the bound derived in docs/firmware.md;
  with the model's entry cost set to what the core measured, the agreement tightens;
* the CLI with --firmware inertial=bundled fills summary.json's inertial_cpu;
* a faulting image ends the run with status "error" naming board, PC, opcode and time.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from emulator.bench import Bench
from emulator.faults import apply_faults
from emulator.firmware import bundled_image_path
from emulator.run import execute
from emulator.config.scenario import load_scenario
from emulator.sim.time import PS_PER_US
from emulator.config.summary_schema import validate_summary

ROOT = Path(__file__).resolve().parent.parent
CONSTANT = ROOT / "tests" / "data" / "scenarios" / "constant_input.toml"
MACHINE_CYCLE_US = 12 / 11.0592  # 1.0851 us
#: calibration: the interrupt entry the core measured for every interrupt taken from idle
MEASURED_ENTRY = ["inertial_board.irq_entry_min_machine_cycles=3", "inertial_board.irq_entry_max_machine_cycles=3"]


def run_sets(source, firmware: str, duration_s: float, extra: tuple[str, ...] = ()) -> tuple[Bench, list]:
    s = load_scenario(source, [f"run.duration_s={duration_s}", f"inertial_board.firmware={firmware}", *extra])
    bench = Bench(s)
    apply_faults(bench)
    records: list = []
    bench.inertial.on_set.append(records.append)
    bench.start()
    bench.run()
    bench.finish(bench.duration_ps)
    return bench, records


def instant_errors_us(model: list, bundled: list) -> list[float]:
    return [(b.centroids_ps[c] - a.centroids_ps[c]) / PS_PER_US
            for a, b in zip(model, bundled) for c in range(4)]


def test_constant_input_gives_every_frame_identical() -> None:
    _, model = run_sets(CONSTANT, "model", 3)
    bench, bundled = run_sets(CONSTANT, "bundled", 3)
    assert len(model) == len(bundled) == 30
    assert [r.frame for r in bundled] == [r.frame for r in model]
    assert bundled[0].frame.flags == 8  # RESET_SEEN on the first frame after power-on
    # the inputs are not trivially equal: the four channels read four different codes
    assert len({bundled[0].frame.ax, bundled[0].frame.az, bundled[0].frame.yaw_rate}) == 3
    fig = bench.inertial_cpu_summary(bench.duration_ps)
    assert fig["executed"] == "instructions" and fig["instructions"] > 10_000


@pytest.fixture(scope="module")
def stadium_pair() -> tuple:
    return run_sets("stadium_paper", "model", 12), run_sets("stadium_paper", "bundled", 12)


def start_latency_bound_us(model_bench: Bench) -> tuple[float, float]:
    """docs/firmware.md, "Start latency": the navigation side N is the model's latency less
    its entry (3..9 machine cycles); the core enters the start handler 3 cycles after RI
    when idle, and at most W = 21 cycles after it when RI comes during the longest handler
    that can run then (the timer-2 tick that starts the guard, 18 cycles with its RETI, and
    the main loop's one instruction after a RETI, 2, plus the polling cycle)."""
    lo = model_bench.latency_us.lo - (9 - 3) * MACHINE_CYCLE_US
    hi = model_bench.latency_us.hi - 3 * MACHINE_CYCLE_US + 21 * MACHINE_CYCLE_US
    return lo, hi


def check_against_model(model_pair: tuple, bundled_pair: tuple, tolerance_us: float) -> list[float]:
    (mb, model), (bb, bundled) = model_pair, bundled_pair
    assert len(model) == len(bundled) > 0
    assert [(r.sequence, r.frame.sequence, r.frame.flags, r.frame.set_index, r.frame.cycle) for r in bundled] == \
           [(r.sequence, r.frame.sequence, r.frame.flags, r.frame.set_index, r.frame.cycle) for r in model]
    errs = instant_errors_us(model, bundled)
    assert max(abs(e) for e in errs) <= tolerance_us
    lo, hi = start_latency_bound_us(mb)
    assert bb.latency_us.n == mb.latency_us.n > 0
    assert lo - 0.01 <= bb.latency_us.lo and bb.latency_us.hi <= hi + 0.01
    assert bb.sync.sets_total == mb.sync.sets_total
    return errs


def test_stadium_sets_agree_with_the_model_within_20_us(stadium_pair) -> None:
    model_pair, bundled_pair = stadium_pair
    errs = check_against_model(model_pair, bundled_pair, 20.0)
    # the codes differ only as the instants do: a few LSB on a moving vehicle, never more
    for a, b in zip(model_pair[1], bundled_pair[1]):
        assert abs(a.frame.ax - b.frame.ax) < 2000 and a.frame.adc_status == b.frame.adc_status
    assert any(e != 0 for e in errs)  # the two really are different executions


def test_the_model_with_the_measured_entry_cost_agrees_tighter(stadium_pair) -> None:
    model_pair, bundled_pair = stadium_pair
    default = instant_errors_us(model_pair[1], bundled_pair[1])
    calibrated_pair = run_sets("stadium_paper", "model", 12, tuple(MEASURED_ENTRY))
    calibrated = instant_errors_us(calibrated_pair[1], bundled_pair[1])
    rms = lambda xs: math.sqrt(sum(x * x for x in xs) / len(xs))  # noqa: E731
    assert rms(calibrated) < 0.5 * rms(default)
    assert abs(sum(calibrated) / len(calibrated)) < 1.5 * MACHINE_CYCLE_US


def test_the_bundled_pipeline_extra_is_what_the_core_measures(stadium_pair) -> None:
    """build.BUNDLED_INERTIAL_PIPELINE_EXTRA_MACHINE_CYCLES against the core: the mean time
    from a set's first sample (the centroid of channel 0) to its frame's last stop bit, C
    firmware on the core less the model's, on the same seed, within 1.5 machine cycles (the
    model draws its interrupt entries from 3..9: their mean over 120 sets is within about 1)."""
    from emulator.build import BUNDLED_INERTIAL_PIPELINE_EXTRA_MACHINE_CYCLES as extra

    (_, model), (_, bundled) = stadium_pair
    assert len(model) == len(bundled) == 120

    def mean_us(records: list) -> float:
        return sum((r.frame_end_ps - r.centroids_ps[0]) / PS_PER_US for r in records) / len(records)

    measured = (mean_us(bundled) - mean_us(model)) / MACHINE_CYCLE_US
    assert abs(measured - extra) < 1.5, measured


@pytest.mark.parametrize("firmware, within_us", [("bundled", 5.0), ("path", None)])
def test_pps_timestamp_with_the_bundled_firmware_times_sets_as_the_model(firmware: str, within_us, tmp_path: Path) -> None:
    """sync.mode = pps-timestamp dates a set by its frame's arrival less the pipeline delay.
    With inertial_board.firmware = "bundled" the delay is the C firmware's: the sync error's
    max and rms within 5 us of the model's (once 729 us off). The same image given by path is
    timed by the model's cost constants, and is off by the C firmware's extra (671 machine
    cycles, 728 us): the rule is the selection's, as docs/firmware.md says."""
    choice = "bundled" if firmware == "bundled" else str(bundled_image_path("inertial"))
    extra = ("sync.mode=pps-timestamp",)
    model, _ = run_sets("stadium_paper", "model", 8, extra)
    core, _ = run_sets("stadium_paper", choice, 8, extra)
    m, c = model.sync.error_us, core.sync.error_us
    assert model.sync.sets_total == core.sync.sets_total == 80
    if within_us is not None:
        assert abs(c.max_abs - m.max_abs) < within_us and abs(c.rms - m.rms) < within_us
    else:
        assert 600 < c.rms < 850


@pytest.mark.parametrize("extra", ["sync.mode=single", "faults=[{kind='pps-loss', start_s=3.0, end_s=6.5}]"])
def test_single_mode_and_pps_loss_free_running_agree_with_the_model(extra: str) -> None:
    (mb, model), (bb, bundled) = run_sets("stadium_paper", "model", 8, (extra,)), run_sets("stadium_paper", "bundled", 8, (extra,))
    assert [(r.sequence, r.frame.flags, r.frame.set_index, r.frame.cycle) for r in bundled] == \
           [(r.sequence, r.frame.flags, r.frame.set_index, r.frame.cycle) for r in model]
    assert max(abs(e) for e in instant_errors_us(model, bundled)) <= 20.0
    for name in ("starts_received", "free_run_entries", "mid_cycle_starts"):
        assert getattr(bb.inertial, name) == getattr(mb.inertial, name), name
    if "pps-loss" in extra:
        assert bb.inertial.free_run_entries == 1 and any(r.frame.flags & 1 for r in bundled)
    else:
        assert bb.inertial.starts_received == 1 and all(r.frame.flags & 4 for r in bundled)


@pytest.mark.slow
def test_stadium_120_s_agrees_with_the_model() -> None:
    check_against_model(run_sets("stadium_paper", "model", 120), run_sets("stadium_paper", "bundled", 120), 20.0)


def test_cli_run_with_the_bundled_firmware_fills_inertial_cpu(tmp_path: Path) -> None:
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "emulator.cli", "run", "stadium_paper", "--firmware", "inertial=bundled",
                        "--set", "run.duration_s=5", "--out", str(out), "--quiet", "--no-plots"],
                       capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    validate_summary(summary)
    cpu = summary["inertial_cpu"]
    assert cpu["executed"] == "instructions"
    assert cpu["instructions"] > 50_000 and cpu["machine_cycles"] >= 5 * 921_600
    assert 0.5 < cpu["idle_fraction"] < 1.0
    assert set(cpu["irq_latency_machine_cycles"]) >= {"int0", "serial", "timer2"}
    assert all(3 <= v["min"] <= v["mean"] <= v["max"] for v in cpu["irq_latency_machine_cycles"].values())
    assert 0 < cpu["stack_max_bytes"] < 248
    assert summary["sync"]["sets_total"] >= 45 and summary["status"] == "complete"
    assert "firmware = \"bundled\"" in (out / "scenario.resolved.toml").read_text()


def test_model_mode_has_null_cpu_figures() -> None:
    result = execute(load_scenario("stadium_paper", ["run.duration_s=1"]), None, plots=False)
    assert result.summary["inertial_cpu"] == {
        "executed": "model", "instructions": None, "machine_cycles": None, "idle_fraction": None,
        "irq_latency_machine_cycles": None, "stack_max_bytes": None,
    }
    nav = result.summary["nav_cpu"]
    assert nav["executed"] == "model" and nav["instructions"] is None and nav["ekf_cycles_per_step"] == {"mean": None, "max": None}


def _patched_hex(address: int, value: int) -> str:
    """The bundled image with the byte at ``address`` replaced (its record's checksum fixed)."""
    out = []
    for line in bundled_image_path("inertial").read_text().splitlines():
        rec = bytearray.fromhex(line[1:])
        n, a = rec[0], (rec[1] << 8) | rec[2]
        if rec[3] == 0 and a <= address < a + n:
            rec[4 + address - a] = value
            rec[-1] = (-sum(rec[:-1])) & 0xFF
        out.append(":" + rec.hex().upper())
    return "\n".join(out) + "\n"


def test_a_faulting_image_stops_the_run_with_status_error_naming_pc_and_opcode(tmp_path: Path) -> None:
    image = tmp_path / "bad.ihx"
    image.write_text(_patched_hex(0x002B, 0xA5))  # the timer-2 vector: 0xA5 is undefined
    scenario = tmp_path / "s.toml"
    scenario.write_text('[run]\nduration_s = 2.0\n[inertial_board]\nfirmware = "bad.ihx"\n')
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "emulator.cli", "run", str(scenario), "--out", str(out), "--quiet", "--no-plots"],
                       capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr
    assert "undefined_opcode at PC 0x002B (opcode 0xA5) at t = 0.0101" in lines[0]
    summary = json.loads((out / "summary.json").read_text())
    validate_summary(summary)
    err = summary["error"]
    assert summary["status"] == "error"
    assert (err["board"], err["kind"], err["pc"], err["opcode"]) == ("inertial", "undefined_opcode", "0x002B", "0xA5")
    assert 0.010 < err["at_s"] < 0.011  # the first timer-2 tick: the first start + 10 ms
    assert summary["link"]["frames_sent"] == 0  # set 0's frame (written at 7 ms) was still on the wire
    assert (out / "timeseries" / "latency.csv").read_text().count("\n") == 2  # the first start, kept


@pytest.mark.parametrize("text, line, problem", [
    (":0300000002003102\n:00000001FF\n", 1, "checksum 0x02 does not match the record (0xCA)"),
    (":0300000002003\n:00000001FF\n", 1, "not an even number of hexadecimal digits"),
    (":03000000020031CA\n", 1, "no end-of-file record"),
    (":03000000020031CA\n0300000002003102\n:00000001FF\n", 2, "does not start with ':'"),
    (":03000000020031CA\n:03000000020031CA\n:00000001FF\n", 2, "overlaps line 1"),
    (":03000000020031CA\n:00000001FF\n:00000001FF\n", 3, "after the end-of-file record of line 2"),
])
def test_a_malformed_image_is_one_line_exit_2_naming_file_and_line(tmp_path: Path, text: str, line: int, problem: str) -> None:
    image = tmp_path / "x.ihx"
    image.write_text(text)
    r = subprocess.run([sys.executable, "-m", "emulator.cli", "run", "stadium_paper", "--firmware", f"inertial={image}",
                        "--out", str(tmp_path / "o"), "--quiet"], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert r.stderr.startswith(f"{image}: line {line}: ") and problem in r.stderr
    assert not (tmp_path / "o").exists()


def test_a_missing_or_malformed_image_is_one_line_exit_2(tmp_path: Path) -> None:
    (tmp_path / "bad.elf").write_bytes(b"garbage\n")
    for arg, text in ((f"inertial={tmp_path / 'none.ihx'}", "no such file"),
                      (f"nav={tmp_path / 'none.elf'}", "no such file"),
                      (f"nav={tmp_path / 'bad.elf'}", "not an ELF file")):
        r = subprocess.run([sys.executable, "-m", "emulator.cli", "run", "stadium_paper", "--firmware", arg,
                            "--out", str(tmp_path / "o"), "--quiet"], capture_output=True, text=True, cwd=ROOT, timeout=120)
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and text in r.stderr


def test_a_scenario_path_is_relative_to_the_scenario_file(tmp_path: Path) -> None:
    (tmp_path / "fw").mkdir()
    shutil.copy(bundled_image_path("inertial"), tmp_path / "fw" / "mine.ihx")
    (tmp_path / "s.toml").write_text('[inertial_board]\nfirmware = "fw/mine.ihx"\n')
    s = load_scenario(tmp_path / "s.toml")
    assert s.inertial_board.firmware == str((tmp_path / "fw" / "mine.ihx").resolve())


@pytest.mark.skipif(shutil.which("sdcc") is None, reason="sdcc (Debian package sdcc) is not installed: the image cannot be rebuilt")
def test_the_committed_image_is_what_the_source_builds(tmp_path: Path) -> None:
    copy = tmp_path / "firmware"
    shutil.copytree(ROOT / "firmware", copy, ignore=shutil.ignore_patterns("build"))
    r = subprocess.run(["sh", str(copy / "build.sh"), "--check"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    # and the check can fail: a one-byte change of the source changes the image
    src = copy / "inertial" / "inertial.c"
    src.write_text(src.read_text().replace("#define HW_ENTRY 3", "#define HW_ENTRY 4"))
    r = subprocess.run(["sh", str(copy / "build.sh"), "--check"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 1 and "firmware/images/inertial.ihx differs" in r.stdout


def test_serve_can_detach_the_executed_board() -> None:
    from emulator.host.server import detach_inertial

    bench = Bench(load_scenario("stadium_paper", ["run.duration_s=2", "inertial_board.firmware=bundled"]))
    bench.start()
    detach_inertial(bench)
    bench.run()
    assert bench.inertial.sequence == 0 and not bench.inertial.running  # the core sent nothing
    assert bench.nav.counters.sets_received == 0


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=12, deadline=None)
@given(st.lists(st.tuples(st.integers(1_000_000, 600_000_000_000), st.integers(0, 255)), max_size=30))
def test_arbitrary_bytes_on_the_link_to_the_firmware_never_crash_it_and_frames_stay_valid(bytes_in) -> None:
    """Bytes of any value sent to the inertial board at any time, beside the starts (through
    the navigation board's transmitter, so on the wire as a UART sends them): the run
    completes, every frame the firmware sends decodes, sequence numbers never repeat."""
    bench = Bench(load_scenario("stadium_paper", ["run.duration_s=0.7", "inertial_board.firmware=bundled"]))
    sent = []
    bench.inertial.on_set.append(sent.append)

    def send(byte: int) -> None:
        bench.nav_link_tx.write(byte)

    for t, byte in sorted(bytes_in):
        bench.kernel.schedule(t, send, byte)
    bench.start()
    bench.run()
    seqs = [r.sequence for r in sent]
    assert seqs == sorted(set(seqs)) and len(sent) >= 1
    assert all(0 <= r.frame.set_index <= 9 for r in sent)

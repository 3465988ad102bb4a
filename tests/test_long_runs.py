"""Long runs: the bench's memory does not grow with the run's length."""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pytest

import emulator.bench as bench_module
from emulator.bench import Bench
from emulator.run import execute, run_scenario
from emulator.config.scenario import load_scenario
from run_support import output_files


def _run_to(scenario: str, overrides: list[str], out: Path, history: tuple[int, int]) -> None:
    """The kept run: with the bench's own history settings (checked, so that the comparison
    below is never of two forgetful runs)."""
    assert (bench_module.CLOCK_HISTORY_S, bench_module.CLOCK_FORGET_EVERY_S) == history
    run_scenario(scenario, overrides, out_dir=out)


@pytest.mark.parametrize(
    ("scenario", "extra"),
    [
        ("stadium_paper", ["ekf.model=exponential"]),
        ("link_noise", ["run.captures=true", "run.trace=true", "run.trace_window_s=[20.0, 22.0]"]),
        ("urban_tunnel", []),
        ("cold_start", []),
        ("sync_drift", ["sync.mode=single"]),
    ],
)
def test_crystals_forgetting_old_segments_change_nothing_in_a_run(tmp_path, monkeypatch, scenario, extra):
    """The same run with the crystals' history cut to 3 s (every 2 s) writes the same bytes,
    and the crystals then hold a handful of segments rather than one per second of run."""
    overrides = ["run.duration_s=30", *extra]
    held: list[Bench] = []
    # the kept run in a worker process, forked here before the history is cut below, side
    # by side with the forgetful one in this process
    with ProcessPoolExecutor(1) as pool:
        defaults = (bench_module.CLOCK_HISTORY_S, bench_module.CLOCK_FORGET_EVERY_S)
        assert defaults != (3, 2)
        kept = pool.submit(_run_to, scenario, overrides, tmp_path / "kept", defaults)
        monkeypatch.setattr(bench_module, "CLOCK_HISTORY_S", 3)
        monkeypatch.setattr(bench_module, "CLOCK_FORGET_EVERY_S", 2)
        execute(load_scenario(scenario, overrides), tmp_path / "forgetful", plots=False, setup=held.append)
        kept.result()
    assert output_files(tmp_path / "forgetful") == output_files(tmp_path / "kept")
    (bench,) = held
    used = [x for x in bench.crystals if x.generated_until_ps > 0]  # the host PC's sent nothing
    assert {x.name for x in used} >= {"nav", "inertial", "adc", "gps-uart"}
    for xtal in used:
        assert xtal.forgotten_before_ps >= 25 * 10**12, xtal.name
        held_segments = (xtal.generated_until_ps - xtal.forgotten_before_ps) // xtal.segment_ps
        assert held_segments <= 3 + 2 + 2, xtal.name  # history + cadence + the second ahead

"""Helpers for tests that compare whole runs: a run's output files, and a CLI run in a child
process with the compiled extensions or the Python code (``INSFIL_PURE=1``)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def output_files(out: Path) -> dict[str, bytes]:
    """{relative path: bytes} of every file a run wrote, run_info.json (wall-clock facts) left out."""
    return {
        p.relative_to(out).as_posix(): p.read_bytes()
        for p in sorted(out.rglob("*"))
        if p.is_file() and p.name != "run_info.json"
    }


def run_cli(name: str, out: Path, *, pure: bool, seconds: float, firmware: list[str]) -> None:
    """``insfil run NAME`` for ``seconds`` with ``--firmware`` each of ``firmware``, in a child
    process; ``pure`` sets INSFIL_PURE=1 (the Python code), else the compiled extensions."""
    env = dict(os.environ)
    env.pop("INSFIL_PURE", None)
    if pure:
        env["INSFIL_PURE"] = "1"
    argv = [sys.executable, "-m", "emulator.cli", "run", name, "--set", f"run.duration_s={seconds:g}",
            "--out", str(out), "--quiet", "--no-plots"]
    for f in firmware:
        argv += ["--firmware", f]
    r = subprocess.run(argv, cwd=ROOT, env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def assert_compiled_and_pure_runs_agree(tmp_path: Path, name: str, seconds: float, firmware: list[str]) -> None:
    """The same run compiled and with INSFIL_PURE=1: every output file byte for byte."""
    run_cli(name, tmp_path / "c", pure=False, seconds=seconds, firmware=firmware)
    run_cli(name, tmp_path / "p", pure=True, seconds=seconds, firmware=firmware)
    compiled, pure = output_files(tmp_path / "c"), output_files(tmp_path / "p")
    assert "summary.json" in compiled
    assert sorted(compiled) == sorted(pure)
    for f in compiled:
        assert compiled[f] == pure[f], f

"""SIGINT and SIGTERM during a run: exit 130 or 143, every file parseable, status interrupted."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_interrupted_run_leaves_valid_outputs(tmp_path, sig, code):
    out = tmp_path / "run"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(
        [sys.executable, "-m", "emulator.cli", "run", "stadium_paper", "--out", str(out), "--quiet", "--no-plots"],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )
    sync_csv = out / "timeseries" / "sync.csv"
    deadline = time.monotonic() + 120
    try:
        # poll (no fixed sleep): wait until the CSV holds data rows
        while time.monotonic() < deadline:
            if sync_csv.exists() and sync_csv.read_text().count("\n") > 20:
                break
            if proc.poll() is not None:
                pytest.fail(f"the run ended before it could be interrupted: {proc.stderr.read().decode()}")
            time.sleep(0.05)
        proc.send_signal(sig)
        rc = proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert rc == code, proc.stderr.read().decode()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted"
    assert 0 < summary["duration_s"] < 600
    assert summary["sync"]["sets_total"] > 0
    for path in (out / "timeseries").glob("*.csv"):
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
        assert rows, path
        width = len(rows[0])
        assert all(len(r) == width for r in rows), f"{path.name}: a truncated row"
    json.loads((out / "run_info.json").read_text())

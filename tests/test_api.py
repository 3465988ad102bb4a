"""The Python API, as the README shows it (the example runs here)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def test_readme_api_example_runs(tmp_path, monkeypatch):
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    block = re.search(r"### Python API\s+```python\n(.*?)```", text, re.S)
    assert block, "README has a Python API example"
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(block.group(1), "README.md", "exec"), namespace)  # noqa: S102 - our own README
    result = namespace["result"]
    assert result.summary["status"] == "complete"
    errors = namespace["errors"]
    assert isinstance(errors, np.ndarray) and errors.shape == (200,)
    assert np.all(np.abs(errors) < 100)  # per-PPS sync error, microseconds
    assert (tmp_path / "out" / "summary.json").exists()


def test_api_accepts_a_dict_and_overrides():
    from emulator.run import run_scenario

    r = run_scenario({"run": {"duration_s": 2}, "ekf": {"enabled": False}}, ["sync.mode=single"])
    assert r.summary["sync"]["mode"] == "single" and r.summary["ekf"]["enabled"] is False
    assert r.out_dir is None

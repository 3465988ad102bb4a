"""The insfil command: exit codes, one-line errors, outputs, determinism, round trips."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from emulator.cli import main

ROOT = Path(__file__).resolve().parent.parent


def run_cli(*args: str, cwd: Path | None = None, env: dict | None = None) -> subprocess.CompletedProcess:
    e = dict(os.environ)
    e["PYTHONPATH"] = str(ROOT) + os.pathsep + e.get("PYTHONPATH", "")
    if env:
        e.update(env)
    return subprocess.run([sys.executable, "-m", "emulator.cli", *args], capture_output=True, text=True,
                          cwd=cwd or ROOT, env=e, timeout=300)


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.startswith("insfil 0.")


@pytest.mark.parametrize(
    "args, message",
    [
        (["run", "--set", "sync.mode=perpps", "--out", "{tmp}/a"],
         r"^--set: sync\.mode: 'perpps' is not allowed; expected one of 'per-pps', 'single', 'pps-timestamp' \(did you mean 'per-pps'\?\)$"),
        (["run", "no_such_scenario", "--out", "{tmp}/b"], r"^no_such_scenario: .*"),
        (["run", "--set", "noequals", "--out", "{tmp}/c"], r"^--set: .*"),
        (["validate", "{tmp}/bad.toml"], r"^.*bad\.toml: line 1, column \d+: .*"),
        (["run", "--set", "run.duration_s=-5", "--out", "{tmp}/d"], r"^--set: run\.duration_s: .*"),
    ],
)
def test_bad_input_exits_2_with_one_line_and_no_traceback(tmp_path, capsys, args, message):
    (tmp_path / "bad.toml").write_text("[run\nduration_s = 5\n")
    argv = [a.replace("{tmp}", str(tmp_path)) for a in args]
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    import re

    assert re.match(message, lines[0]), lines[0]


def test_out_refuses_a_foreign_non_empty_directory_without_force(tmp_path, capsys):
    (tmp_path / "precious.txt").write_text("mine")
    code = main(["run", "--set", "run.duration_s=1", "--out", str(tmp_path), "--quiet", "--no-plots"])
    assert code == 2
    assert "use --force" in capsys.readouterr().err
    assert main(["run", "--set", "run.duration_s=1", "--out", str(tmp_path), "--quiet", "--no-plots", "--force"]) == 0
    assert (tmp_path / "precious.txt").read_text() == "mine"
    # a finished run's folder is not replaced without --force (issue 17 item 3)
    assert main(["run", "--set", "run.duration_s=1", "--out", str(tmp_path), "--quiet", "--no-plots"]) == 2
    assert "holds a finished run" in capsys.readouterr().err
    assert main(["run", "--set", "run.duration_s=1", "--out", str(tmp_path), "--quiet", "--no-plots", "--force"]) == 0
    assert (tmp_path / "precious.txt").read_text() == "mine"


def test_run_leaves_the_contract_files(tmp_path):
    out = tmp_path / "out"
    assert main(["run", "stadium_paper", "--set", "run.duration_s=3", "--out", str(out), "--quiet", "--no-plots"]) == 0
    for name in ("summary.json", "run_info.json", "scenario.resolved.toml", "timeseries/sync.csv", "timeseries/gps.csv"):
        assert (out / name).exists(), name
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "complete" and s["duration_s"] == 3.0
    assert s["sync"]["sets_total"] == 30 and s["link"]["frames_sent"] == 30
    info = json.loads((out / "run_info.json").read_text())
    assert info["realtime_factor"] > 0 and "wall_s" in info


def test_resolved_scenario_reproduces_a_byte_identical_summary(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["run", "stadium_paper", "--set", "run.duration_s=4", "--set", "clocks.inertial.ppm=20",
                 "--out", str(a), "--quiet", "--no-plots"]) == 0
    assert main(["run", str(a / "scenario.resolved.toml"), "--out", str(b), "--quiet", "--no-plots"]) == 0
    sa = json.loads((a / "summary.json").read_text())
    sb = json.loads((b / "summary.json").read_text())
    sa.pop("scenario"), sb.pop("scenario")  # the name is the file's
    assert sa == sb
    assert (a / "timeseries" / "sync.csv").read_bytes() == (b / "timeseries" / "sync.csv").read_bytes()


def test_same_seed_byte_identical_across_hash_seeds(tmp_path):
    outs = []
    for h in ("1", "2"):
        out = tmp_path / f"h{h}"
        r = run_cli("run", "stadium_paper", "--set", "run.duration_s=4", "--out", str(out), "--quiet", "--no-plots",
                    env={"PYTHONHASHSEED": h})
        assert r.returncode == 0, r.stderr
        outs.append(out)
    for name in ("summary.json", "timeseries/sync.csv", "timeseries/gps.csv", "timeseries/ekf.csv"):
        assert (outs[0] / name).read_bytes() == (outs[1] / name).read_bytes(), name


def test_another_seed_changes_the_outputs(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["run", "--set", "run.duration_s=3", "--out", str(a), "--quiet", "--no-plots"]) == 0
    assert main(["run", "--set", "run.duration_s=3", "--seed", "7", "--out", str(b), "--quiet", "--no-plots"]) == 0
    assert (a / "timeseries" / "sync.csv").read_bytes() != (b / "timeseries" / "sync.csv").read_bytes()


def test_bundled_scenario_by_name_from_an_empty_directory(tmp_path):
    r = run_cli("run", "stadium_paper", "--set", "run.duration_s=2", "--out", "o", "--quiet", "--no-plots", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "o" / "summary.json").exists()


def test_list_and_validate_bundled(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "stadium_paper" in out and "sync_drift" in out
    scen = sorted(str(p) for p in (ROOT / "scenarios").glob("*.toml"))
    assert main(["validate", *scen]) == 0
    assert capsys.readouterr().err == ""


def test_compare_sync_writes_compare_json(tmp_path, capsys):
    assert main(["compare-sync", "sync_drift", "--set", "run.duration_s=20", "--out", str(tmp_path), "--quiet"]) == 0
    data = json.loads((tmp_path / "compare.json").read_text())
    assert set(data["modes"]) == {"per-pps", "single", "pps-timestamp"}
    single = data["modes"]["single"]["error_us"]["max_abs"]
    per_pps = data["modes"]["per-pps"]["error_us"]["max_abs"]
    assert single > 10 * per_pps  # 100 ppm x 20 s = 2 ms against tens of us
    assert "per-pps" in capsys.readouterr().out


def test_compare_sync_with_the_nav_firmware_on_its_core_prints_its_table(tmp_path, capsys):
    """With the navigation firmware on its core compare-sync prints its table and writes
    compare.json (once the core's sets_lost was null and the table ended in "internal
    error" after all three runs); sets_lost is now the firmware's own counter, read from
    its RAM (a null figure is printed as '-': the next test)."""
    assert main(["compare-sync", "sync_drift", "--set", "run.duration_s=1", "--firmware", "nav=bundled",
                 "--out", str(tmp_path), "--quiet"]) == 0
    data = json.loads((tmp_path / "compare.json").read_text())
    assert all(data["modes"][m]["sets_lost"] == 0 for m in ("per-pps", "single", "pps-timestamp"))
    lines = capsys.readouterr().out.splitlines()
    per_pps = next(line for line in lines if line.startswith("per-pps"))
    assert per_pps.split()[-1] == "0" and int(per_pps.split()[-2]) >= 9


def test_the_compare_table_shows_an_unmeasured_figure_as_a_dash():
    from emulator.commands.compare_sync import table

    block = {"error_us": {"max_abs": 1.5, "rms": None, "final": -2.0}, "sets_total": 10, "sets_lost": None}
    head, row = table({"per-pps": block})
    assert head.split()[0] == "mode" and row.split() == ["per-pps", "1.500", "-", "-2.000", "10", "-"]


def test_nmea_command_writes_a_parseable_log(tmp_path):
    from protocol.nmea import NmeaStreamDecoder

    out = tmp_path / "gps.log"
    assert main(["nmea", "--duration", "5", "--out", str(out)]) == 0
    dec = NmeaStreamDecoder()
    recs = dec.feed(out.read_bytes())
    assert len(recs) == 5 * 4
    assert set(dec.rejected) <= {"comment"}


@pytest.mark.parametrize(
    "command",
    [
        ["run", "--set", "run.duration_s=1", "--quiet", "--no-plots", "--out", "{bad}"],
        ["compare-sync", "--set", "run.duration_s=1", "--quiet", "--out", "{bad}"],
        ["sweep", "stadium_paper", "--set", "run.duration_s=1", "--vary", "run.seed=1:2:2", "--quiet", "--out", "{bad}"],
        ["serve", "--pty", "host={tmp}/host", "--duration", "1", "--out", "{bad}"],
        ["nmea", "--duration", "1", "--out", "{bad}.nmea"],
    ],
    ids=["run", "compare-sync", "sweep", "serve", "nmea"],
)
def test_an_out_path_that_cannot_be_created_is_bad_input(tmp_path, command):
    """Under a regular file no directory can be made (even as root): exit 2, one line naming --out."""
    (tmp_path / "plain").write_text("a file")
    bad = tmp_path / "plain" / "sub"
    r = run_cli(*(a.format(bad=bad, tmp=tmp_path) for a in command))
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"insfil: --out {bad}") and "cannot" in lines[0], r.stderr
    assert "Traceback" not in r.stderr


def test_a_bare_insfil_is_insfil_run_and_help_says_so(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "With no COMMAND, 'insfil' is 'insfil run'" in " ".join(capsys.readouterr().out.split())


def test_a_run_into_an_earlier_runs_directory_leaves_none_of_its_files(tmp_path):
    """The earlier run wrote ekf.csv, a trace and captures; the later one none of them:
    afterwards only the later run's files are there, and a file of the user's stays."""
    out = tmp_path / "d"
    assert main(["run", "--set", "run.duration_s=15", "--set", "vehicle.start_delay_s=0", "--trace",
                 "--set", "run.captures=true", "--out", str(out), "--quiet", "--no-plots"]) == 0
    assert (out / "timeseries" / "ekf.csv").read_text().count("\n") > 50
    assert (out / "trace.vcd").exists() and any((out / "captures").glob("*.csv"))
    (out / "my_notes.txt").write_text("mine")
    assert main(["run", "--set", "run.duration_s=2", "--set", "ekf.enabled=false", "--set", "run.timeseries=false",
                 "--out", str(out), "--quiet", "--no-plots", "--force"]) == 0
    left = sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file())
    assert left == [".insfil-output", "my_notes.txt", "run_info.json", "scenario.resolved.toml", "summary.json"], left
    assert json.loads((out / "summary.json").read_text())["duration_s"] == 2.0


def test_nmea_duration_errors_name_duration_not_set(capsys):
    assert main(["nmea", "--duration", "0"]) == 2
    assert capsys.readouterr().err.startswith("--duration: run.duration_s: 0.0 is out of range")


def test_a_scenario_file_with_a_byte_order_mark_loads(tmp_path):
    from emulator.config.scenario import load_scenario

    f = tmp_path / "bom.toml"
    f.write_bytes(b"\xef\xbb\xbf[run]\nduration_s = 2\n")
    assert load_scenario(f).run.duration_s == 2.0


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="no /dev/full on this machine")
def test_a_full_disk_is_one_line_and_exit_1_without_a_traceback():
    with open("/dev/full", "w") as full:
        r = subprocess.run([sys.executable, "-m", "emulator.cli", "nmea", "--duration", "3"], stdout=full,
                           stderr=subprocess.PIPE, text=True, cwd=ROOT, timeout=120,
                           env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert r.returncode == 1
    assert r.stderr.strip() == "insfil: cannot write the output: No space left on device", r.stderr

"""Profile the stadium run (cProfile) and save the top 15 functions with the date and CPU.

    python benchmarks/profile_run.py [--duration S] [--set KEY=VALUE ...]

Writes benchmarks/results/<date>-profile.txt (a file per day; commit it with the change it
measures).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import platform
import pstats
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    args = ap.parse_args()
    from emulator.run import run_scenario

    overrides = [f"run.duration_s={args.duration}", *args.overrides]
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    run_scenario("stadium_paper", overrides)
    prof.disable()
    wall = time.perf_counter() - t0
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(15)
    out_dir = ROOT / "benchmarks" / "results"
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{time.strftime('%Y-%m-%d')}-profile.txt"
    header = (
        f"# insfil profile, {time.strftime('%Y-%m-%d %H:%M')}, CPU: {cpu_model()}, python {platform.python_version()}\n"
        f"# stadium_paper {' '.join(overrides)}: {wall:.2f} s under cProfile\n\n"
    )
    path.write_text(header + buf.getvalue(), encoding="utf-8")
    print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""``insfil run``: run a scenario and write its outputs (the default command)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from emulator.commands.common import (
    EXIT_OK,
    ProgressLine,
    add_gdb_options,
    add_scenario_options,
    check_out_dir,
    default_out,
    gdb_endpoints,
    load,
)


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``run`` to ``insfil``'s sub-commands."""
    p = subparsers.add_parser("run", help="run a scenario and write its outputs",
                              description="Run a scenario; writes summary.json, run_info.json, scenario.resolved.toml, "
                                          "timeseries/*.csv and (with matplotlib) plots/*.png to --out.")
    add_scenario_options(p)
    p.add_argument("--out", type=Path, default=None, help="output directory (default: runs/<scenario>-<timestamp>/)")
    p.add_argument("--trace", action="store_true", help="also write trace.vcd (sets run.trace)")
    p.add_argument("--no-plots", action="store_true", help="do not write plots")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--force", action="store_true", help="write into an existing non-empty directory that is not an insfil output")
    add_gdb_options(p)
    return p


def main(args: argparse.Namespace) -> int:
    """Run the scenario of ``args``; one line at the end unless ``--quiet``."""
    from emulator.run import execute  # the bench: loaded when a run starts, not for --help

    extra = ["run.trace=true"] if args.trace else []
    scenario = load(args, extra)
    gdb = gdb_endpoints(args)
    out = args.out if args.out is not None else default_out(scenario.name)
    check_out_dir(out, args.force)
    progress = ProgressLine(not args.quiet and not gdb)
    try:
        result = execute(scenario, out, progress=progress, handle_signals=True, plots=not args.no_plots,
                         gdb=gdb, gdb_wait=args.gdb_wait)
    finally:
        progress.done()
    if result.plots_skipped:
        print(f"insfil: {result.plots_skipped}", file=sys.stderr)
    if not args.quiet:
        from emulator.hw.native import notices

        for line in notices():   # a compiled core part that could not be loaded
            print(f"insfil: {line}", file=sys.stderr)
        s = result.summary
        print(f"{out}: {s['status']}, {s['duration_s']:g} s simulated in {result.wall_s:.2f} s "
              f"({s['duration_s'] / max(result.wall_s, 1e-9):.0f}x), {sync_words(s['sync'])}")
    return EXIT_OK


def sync_words(sync: dict) -> str:
    """The sync figure of the last line: the worst error, or that no set arrived."""
    worst = sync["error_us"]["max_abs"]
    return "no set received (sync error null)" if worst is None else f"sync error max {worst:.1f} us"

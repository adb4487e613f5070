"""``masterhelper demo``: the paper's scenario with master-helper and master-only sharing."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..app.runner import run as run_scenario
from ..app.scenario import load
from .common import EXIT_FAILED, EXIT_OK, run_progress
from .summary import format_summary

HELP = "the paper's scenario: master-helper and master-only runs"
SCENARIOS = ("paper_planar", "paper_planar_master_only")


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("demo", help=HELP,
                       description="run the paper's Section 6 scenario with master-helper "
                       "and master-only sharing; print summaries and where the results are")
    p.add_argument("--out", metavar="DIR", default="runs", help="parent folder (default runs)")
    return p


def run(args: argparse.Namespace) -> int:
    status = EXIT_OK
    for name in SCENARIOS:
        sc = load(name)
        result = run_scenario(sc, Path(args.out) / sc.name, progress=run_progress(sc.name))
        print(format_summary(result.summary))
        print(f"results in {result.out_dir}/: " + ", ".join(f.name for f in result.files))
        print()
        status = max(status, EXIT_OK if result.log.complete else EXIT_FAILED)
    print(f"open {Path(args.out) / 'paper_planar' / 'replay.html'} in a browser to watch "
          "the master-helper run")
    return status

"""``masterhelper replay DIR``: write or stream the meshcat replay of a finished run."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ..app.outputs import check_writable, load_log
from ..app.replay import play_live, write_replay_html
from ..app.scenario import load
from ..errors import MasterHelperError
from .common import EXIT_OK

HELP = "write or stream the meshcat replay of a finished run"


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("replay", help=HELP, description=HELP)
    p.add_argument("run_dir", metavar="DIR", help="a run's output folder (holds log.npz)")
    p.add_argument("--html", metavar="FILE", help="write the replay page here "
                   "(default DIR/replay.html)")
    p.add_argument("--live", action="store_true",
                   help="stream to a meshcat server, print its URL, wait for Ctrl-C")
    return p


def run(args: argparse.Namespace) -> int:
    run_dir = Path(args.run_dir)
    html = Path(args.html) if args.html else run_dir / "replay.html"
    if not args.live:
        check_writable(html, folder=False)
    meta, arrays = load_log(run_dir / "log.npz")
    sc = load(meta["scenario_path"])
    names = [a.name for a in sc.team.arms]
    if names != meta["arms"]:
        raise MasterHelperError(f"{run_dir}: the log's arms {meta['arms']} no longer match "
                                f"the scenario's {names}")
    qs = [arrays[f"{n}/q"] for n in names]
    args_ = (sc.team.arms, sc.team.payload.shape, arrays["t"], qs, arrays["object_poses"])
    if args.live:
        url = play_live(*args_)
        print(f"meshcat replay at {url} (Ctrl-C to stop)")
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            return EXIT_OK
    write_replay_html(html, *args_, title=sc.name)
    print(f"wrote {html}")
    return EXIT_OK

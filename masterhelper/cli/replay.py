"""``masterhelper replay DIR``: write, still or stream the meshcat replay of a finished run."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ..app.outputs import check_writable
from ..app.replay import play_run_live, write_run_replay
from ..app.replay_run import load_view, replay_duration, write_still
from ..app.replay_still import instant_url, parse_instant
from .common import EXIT_OK

HELP = "write, still or stream the meshcat replay of a finished run"


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("replay", help=HELP, description=HELP)
    p.add_argument("run_dir", metavar="DIR", help="a run's output folder (holds log.npz)")
    p.add_argument("--html", metavar="FILE", help="write the replay page here "
                   "(default DIR/replay.html)")
    p.add_argument("--live", action="store_true",
                   help="stream to a meshcat server, print its URL, wait for Ctrl-C")
    p.add_argument("--at", metavar="SECONDS", help="an instant of the run: print the "
                   "page's link to it (FILE#t=SECONDS); with --png, the still's instant")
    p.add_argument("--png", metavar="FILE", help="render the page paused at --at (default 0) "
                   "to this PNG in headless Chromium (Debian package chromium)")
    return p


def run(args: argparse.Namespace) -> int:
    run_dir = Path(args.run_dir)
    html = Path(args.html) if args.html else None
    for target in (html, Path(args.png) if args.png else None):
        if target is not None and not args.live:
            check_writable(target, folder=False)
    view = load_view(run_dir)
    at = None if args.at is None else parse_instant(args.at, replay_duration(view))
    if args.live:
        url = play_run_live([view])
        print(f"meshcat replay at {url}{'' if at is None else f'#t={at:g}'} (Ctrl-C to stop)")
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            return EXIT_OK
    if args.png:
        png = write_still(view, 0.0 if at is None else at, args.png, html=html)
        print(f"wrote {png}" + (f" and {html}" if html else ""))
        return EXIT_OK
    page = write_run_replay(html or run_dir / "replay.html", [view])
    print(f"wrote {page}" + ("" if at is None else f"; this instant: {instant_url(page, at)}"))
    return EXIT_OK

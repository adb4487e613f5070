"""The ``masterhelper`` command line.

Exit codes: 0 success, 1 a check failed (``verify`` above tolerance, a run
that diverged or was interrupted), 2 bad input (one line on stderr, no
traceback, nothing written).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path

from .. import __version__
from ..errors import IKError, MasterHelperError, ScenarioError, close_matches
from ..ros2 import cli as ros2_cli
from .capacity import add_parser as add_capacity_parser
from .capacity import cmd_capacity
from .sweep import add_parser as add_sweep_parser
from .sweep import cmd_sweep

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2

DESCRIPTION = """\
Master-helper torque sharing for teams of torque-limited robot arms carrying
one object (Gao & Cheng, Mechatronics 1991), on Pinocchio.

The master arm runs computed-torque control as if it alone carried the object;
its torques are clipped at its limits; what it could not give is handed on
through the object to the next arm, and so on down the team.

A SCENARIO is a TOML file (see README, "Scenario format") or the name of a
bundled one (`masterhelper scenarios` lists them)."""

EPILOG = """\
examples:
  masterhelper run paper_planar                 simulate, write runs/paper_planar/
  masterhelper verify scenarios/paper_planar.toml
  masterhelper run ur5_ring --set ring.m=4      override a scenario key
  masterhelper compare paper_planar             every allocator side by side
  masterhelper replay runs/paper_planar --live  stream to a meshcat server
"""


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line and exit code 2."""

    def error(self, message: str):  # noqa: D401
        root = self.prog.split()[0]  # subcommands too: "masterhelper: error: ..."
        self.exit(EXIT_BAD_INPUT, f"{root}: error: {message} (see {self.prog} --help)\n")


def _parse_set(items: list[str]) -> dict:
    """``KEY=VALUE`` pairs, VALUE read as a TOML value (bare words are strings)."""
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib  # type: ignore[no-redef]
    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise MasterHelperError(f"--set {item!r}: expected KEY=VALUE, e.g. ring.m=4")
        try:
            out[key] = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            out[key] = text
    return out


def build_parser() -> argparse.ArgumentParser:
    from ..control.allocator import REGISTRY

    allocator_help = "override the scenario's allocator: " + "; ".join(
        f"{name} ({cls.summary})" if cls.summary else name for name, cls in REGISTRY.items())
    parser = _Parser(prog="masterhelper", description=DESCRIPTION, epilog=EPILOG,
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"masterhelper {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    def scenario_cmd(name: str, help_: str) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_, description=help_)
        p.add_argument("scenario", metavar="SCENARIO", help="scenario file or bundled name")
        p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override a scenario key, e.g. --set ring.m=4 (repeatable)")
        return p

    p = scenario_cmd("run", "simulate a scenario; print a summary; write summary.json, "
                     "log.npz, plots and replay.html")
    p.add_argument("--out", metavar="DIR", help="output folder (default: the scenario's "
                   "output.dir, else runs/<scenario name>)")
    p.add_argument("--allocator", metavar="NAME", help=allocator_help)
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--no-replay", action="store_true", help="skip replay.html")
    p.add_argument("--quiet", action="store_true", help="no progress bar")

    p = scenario_cmd("verify", "check the controller against Pinocchio's constrained "
                     "forward dynamics on the reference (feedback zero); exit 1 above 1e-8")
    p.add_argument("--allocator", metavar="NAME", help=allocator_help)
    p.add_argument("--states", type=int, default=50, metavar="N",
                   help="number of reference states (default 50)")

    scenario_cmd("check", "validate a scenario file and its path through every arm's "
                 "workspace (inverse kinematics), without simulating")

    p = scenario_cmd("compare", "run every allocator on a scenario; print a table; write "
                     "compare.json and compare.png")
    p.add_argument("--out", metavar="DIR", help="output folder (default runs/<name>-compare)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")

    sub.add_parser("scenarios", help="list the bundled scenarios",
                   description="list the bundled scenarios")

    p = sub.add_parser("replay", help="write or stream the meshcat replay of a finished run",
                       description="write or stream the meshcat replay of a finished run")
    p.add_argument("run_dir", metavar="DIR", help="a run's output folder (holds log.npz)")
    p.add_argument("--html", metavar="FILE", help="write the replay page here "
                   "(default DIR/replay.html)")
    p.add_argument("--live", action="store_true",
                   help="stream to a meshcat server, print its URL, wait for Ctrl-C")

    p = sub.add_parser("demo", help="the paper's scenario: master-helper and master-only runs",
                       description="run the paper's Section 6 scenario with master-helper "
                       "and master-only sharing; print summaries and where the results are")
    p.add_argument("--out", metavar="DIR", default="runs", help="parent folder (default runs)")

    add_sweep_parser(sub)
    add_capacity_parser(sub)
    ros2_cli.add_parsers(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_BAD_INPUT
    try:
        return COMMANDS[args.command](args)
    except MasterHelperError as exc:
        print(f"masterhelper: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("masterhelper: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (`... | head`): stop quietly
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_FAILED


# ---------------------------------------------------------------- commands
def _load(args):
    from . import scenario

    return scenario.load(args.scenario, _parse_set(getattr(args, "set", [])))


def _check_allocator(name: str | None) -> None:
    from ..control.allocator import allocator_names

    names = allocator_names()
    if name and name not in names:
        hint = close_matches(name, names)
        sug = f"did you mean {hint[0]!r}?" if hint else f"expected one of {', '.join(names)}"
        raise MasterHelperError(f"--allocator {name!r}: unknown; {sug}")


@contextlib.contextmanager
def _on_trajectory(sc):
    """An IK failure is bad input too: name the trajectory and where the object was."""
    try:
        yield
    except IKError as exc:
        xyz = [round(float(x), 4) for x in sc.trajectory.sample(exc.time)[0].translation]
        raise ScenarioError(str(sc.path), "trajectory",
                            f"{exc}; object at xyz = {xyz} m") from None


def cmd_check(args) -> int:
    from .runner import reference_for

    sc = _load(args)
    with _on_trajectory(sc):  # the path must stay in every arm's workspace
        ref = reference_for(sc)
    print(f"{sc.path}: ok — {sc.name}: {sc.team.m} arm(s), allocator {sc.allocator}, "
          f"{sc.duration:g} s at {1 / sc.control_dt:g} Hz, IK along {len(ref.times)} samples")
    print(sc.team.describe())
    return EXIT_OK


def cmd_scenarios(args) -> int:
    from .scenario import bundled

    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib  # type: ignore[no-redef]
    for path in bundled():
        try:
            desc = tomllib.loads(path.read_text()).get("description", "")
        except (OSError, tomllib.TOMLDecodeError):
            desc = "(unreadable)"
        print(f"{path.stem:<28} {desc}")
    return EXIT_OK


def cmd_verify(args) -> int:
    from .runner import VERIFY_TOLERANCE, verify

    if args.states < 1:
        raise MasterHelperError(f"--states = {args.states}: must be >= 1")
    _check_allocator(args.allocator)
    sc = _load(args)
    with _on_trajectory(sc):
        result = verify(sc, args.allocator, states=args.states)
    print(json.dumps(result))
    worst = max(result["max_joint_acc_error"], result["max_object_acc_error"])
    return EXIT_OK if worst <= VERIFY_TOLERANCE else EXIT_FAILED


def _progress(args, label: str):
    if getattr(args, "quiet", False):
        return None
    from .progress import text_progress

    return text_progress(label)


def cmd_run(args) -> int:
    from .runner import run

    _check_allocator(args.allocator)
    sc = _load(args)
    with _on_trajectory(sc):
        result = run(sc, args.out, args.allocator, progress=_progress(args, sc.name),
                     plots=False if args.no_plots else None,
                     replay=False if args.no_replay else None)
    print(format_summary(result.summary))
    print(f"results in {result.out_dir}/: " + ", ".join(f.name for f in result.files))
    if not result.log.complete:
        print(f"masterhelper: run stopped early: {result.log.stop_reason}", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


def cmd_demo(args) -> int:
    from .runner import run
    from .scenario import load

    status = EXIT_OK
    for name in ("paper_planar", "paper_planar_master_only"):
        sc = load(name)
        result = run(sc, Path(args.out) / sc.name, progress=_progress(args, sc.name))
        print(format_summary(result.summary))
        print(f"results in {result.out_dir}/: " + ", ".join(f.name for f in result.files))
        print()
        status = max(status, EXIT_OK if result.log.complete else EXIT_FAILED)
    print(f"open {Path(args.out) / 'paper_planar' / 'replay.html'} in a browser to watch "
          "the master-helper run")
    return status


def cmd_replay(args) -> int:
    from .outputs import check_writable, load_log
    from .replay import play_live, write_replay_html
    from .scenario import load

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
        import time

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


def cmd_compare(args) -> int:
    from .compare import compare, format_table
    from .outputs import check_writable

    sc = _load(args)
    out = Path(args.out) if args.out else Path("runs") / f"{sc.name}-compare"
    check_writable(out)  # fail before every allocator has run
    with _on_trajectory(sc):
        rows, files = compare(sc, out, progress=not getattr(args, "quiet", False))
    print(format_table(rows))
    print(f"results in {out}/: " + ", ".join(f.name for f in files))
    return EXIT_OK


COMMANDS = {"run": cmd_run, "verify": cmd_verify, "check": cmd_check, "scenarios": cmd_scenarios,
            "replay": cmd_replay, "demo": cmd_demo, "compare": cmd_compare, "sweep": cmd_sweep,
            "capacity": cmd_capacity,
            "ros2": lambda args: ros2_cli.cmd_ros2(args, _load),
            "ros2-sim": lambda args: ros2_cli.cmd_ros2_sim(args, _load)}


def format_summary(s: dict) -> str:
    """A summary.json as a table a person can read."""
    lines = [f"{s['scenario']} — allocator {s['allocator']}, {s['duration_s']:g} s simulated "
             f"(control {1e3 * s['control_dt_s']:g} ms, sim {1e3 * s['sim_dt_s']:g} ms) "
             f"in {s['wall_time_s']:.2f} s" + ("" if s.get("complete", True) else " [INCOMPLETE]")]
    header = f"  {'arm':<10} {'role':<7} {'limit [N m]':<24} {'peak |tau|':<24} " \
             f"{'peak required':<24} {'saturated [s]':<20} viol"
    lines.append(header)
    for a in s["arms"]:
        def fmt(xs):
            return "—" if xs is None else " ".join(f"{x:.0f}" for x in xs)
        sat = " ".join(f"{x:.2f}" for x in a["saturated_time_s"])
        lines.append(f"  {a['name']:<10} {a['role']:<7} {fmt(a['torque_limit']):<24} "
                     f"{fmt(a['peak_abs_torque']):<24} {fmt(a['peak_abs_required_torque']):<24} "
                     f"{sat:<20} {a['max_limit_violation']:.1e}")
    t, c, w = s["tracking"], s["constraint"], s["internal_wrench"]
    lines.append(f"  tracking: max {1e3 * t['max_position_error_m']:.4g} mm, "
                 f"rms {1e3 * t['rms_position_error_m']:.4g} mm, "
                 f"max {1e3 * t['max_orientation_error_rad']:.4g} mrad")
    lines.append(f"  constraint residual: {c['max_position_residual_m']:.2e} m, "
                 f"{c['max_orientation_residual_rad']:.2e} rad;  "
                 f"unmet: {s['unmet_deficit']['max_norm']:.3g} N m")
    lines.append("  " + _internal_line(w, s.get("load_share"), s.get("squeeze")))
    return "\n".join(lines)


def _internal_line(w: dict, share: dict | None, squeeze: dict | None) -> str:
    """The summary's internal forces in one line (virtual linkage, load share, squeeze)."""
    if "max_tension_N" not in w:
        text = f"internal forces: {w.get('reason', 'not available')}"
    else:
        text = (f"internal forces (virtual linkage): max tension {w['max_tension_N']:.1f} N, "
                f"max compression {w['max_compression_N']:.1f} N, "
                f"max internal moment {w['max_internal_moment_Nm']:.1f} N m")
        if "max_normal_force_N" in w:
            text += f", max normal force {w['max_normal_force_N']:.1f} N"
    if share:
        text += (f";  load share imbalance: {share['max_force_imbalance_N']:.1f} N, "
                 f"{share['max_torque_imbalance_Nm']:.1f} N m")
    if squeeze and squeeze.get("set_N") is not None:
        set_ = ", ".join(f"{x:g}" for x in squeeze["set_N"])
        text += (f";  squeeze set [{set_}] N, realized within "
                 f"{squeeze['max_deviation_N']:.3g} N")
    return text


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

"""A run's summary.json as a table a person can read (``run``, ``demo``)."""

from __future__ import annotations

from ..app.verdict import Verdict


def format_summary(s: dict) -> str:
    """A summary.json as a table a person can read: the verdict first, in one line;
    the arm table's columns as wide as their widest cell."""
    lines = []
    if "followed" in s:
        lines.append(Verdict(s["followed"], s.get("followed_reasons", [])).line())
    lines.append(f"{s['scenario']} — allocator {s['allocator']}, {s['duration_s']:g} s simulated "
                 f"(control {1e3 * s['control_dt_s']:g} ms, sim {1e3 * s['sim_dt_s']:g} ms) "
                 f"in {s['wall_time_s']:.2f} s" + ("" if s.get("complete", True)
                                                  else " [INCOMPLETE]"))

    def fmt(xs):
        return "—" if xs is None else " ".join(f"{x:.0f}" for x in xs)

    def ratio(a):
        r = a.get("max_velocity_ratio")
        return "—" if r is None else f"{r:.2f}"

    head = ["arm", "role", "limit [N m]", "peak |tau|", "peak required", "saturated [s]",
            "viol", "|v|/limit"]
    rows = [[a["name"], a["role"], fmt(a["torque_limit"]), fmt(a["peak_abs_torque"]),
             fmt(a["peak_abs_required_torque"]),
             " ".join(f"{x:.2f}" for x in a["saturated_time_s"]),
             f"{a['max_limit_violation']:.1e}", ratio(a)] for a in s["arms"]]
    widths = [max(len(h), *(len(r[c]) for r in rows)) for c, h in enumerate(head)]
    for r in [head] + rows:
        lines.append("  " + " ".join(cell.ljust(w) for cell, w in zip(r, widths)).rstrip())
    t, c, w = s["tracking"], s["constraint"], s["internal_wrench"]
    lines.append(f"  tracking: max {1e3 * t['max_position_error_m']:.4g} mm, "
                 f"rms {1e3 * t['rms_position_error_m']:.4g} mm, "
                 f"max {1e3 * t['max_orientation_error_rad']:.4g} mrad")
    lines.append(f"  constraint residual: {c['max_position_residual_m']:.2e} m, "
                 f"{c['max_orientation_residual_rad']:.2e} rad;  "
                 f"unmet: {s['unmet_deficit']['max_norm']:.3g} N m")
    lines.append("  " + internal_line(w, s.get("load_share"), s.get("squeeze")))
    if "time_scaling" in s:
        lines.append("  " + scaling_line(s["time_scaling"]))
    return "\n".join(lines)


def scaling_line(ts: dict) -> str:
    """The summary's ``time_scaling`` in one line."""
    if ts["stopped"]:
        head = (f"time scaling: stopped at s = {ts['stop_s']:.4g}"
                + (f" (t = {ts['stop_t_s']:.4g} s)" if ts["stop_t_s"] is not None else ""))
    elif ts["arrived"]:
        head = (f"time scaling: arrived at {ts['arrival_s']:.4g} s "
                f"({1e3 * ts['delay_s']:.4g} ms late)")
    else:
        head = f"time scaling: not arrived (s = {ts['final_s']:.4g})"
    ratio = ts["min_speed_ratio"]
    speed = "" if ratio is None else f", slowest {100 * ratio:.3g} % of the nominal speed"
    return (f"{head}{speed}; path error {1e3 * ts['path_error_m']:.4g} mm, against the "
            f"original timing {1e3 * ts['nominal_timing_error']['max_position_error_m']:.4g} mm")


def internal_line(w: dict, share: dict | None, squeeze: dict | None) -> str:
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
        dev = squeeze.get("max_deviation_N")
        if dev is None:
            text += f";  squeeze set [{set_}] N, not measured"
        else:
            after = squeeze.get("after_s", 0.0)
            text += (f";  squeeze set [{set_}] N, felt within {dev:.3g} N after {after:g} s "
                     f"({squeeze.get('source', 'plant')})")
    return text

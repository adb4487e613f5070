"""A run's summary.json as a table a person can read (``run``, ``demo``)."""

from __future__ import annotations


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
    lines.append("  " + internal_line(w, s.get("load_share"), s.get("squeeze")))
    return "\n".join(lines)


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
        text += (f";  squeeze set [{set_}] N, realized within "
                 f"{squeeze['max_deviation_N']:.3g} N")
    return text

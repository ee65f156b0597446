"""The summary table `wmm analyze` and `wmm demo` print (from a metrics.json dict)."""

from __future__ import annotations

from wmm_control.bag.timeseries import LOOP_KEYS

__all__ = ["summary_table"]


def _unit(name: str) -> str:
    return "m" if name in ("x_R", "y_R") else "rad"


def summary_table(m: dict) -> str:
    """Violations, RMS errors per output, max torque per actuator, saturation and real-time factor; for a bag,
    what the loop did."""
    lines = [f"scenario {m['scenario']} · controller {m['controller']} · plant {m['plant']} · "
             f"{m['duration_s']:.3f} s sim ({m['steps']} steps of {m['dt_s'] * 1e3:g} ms)",
             f"PPF violations: {m['ppf_violations']} samples (min margin {m['ppf_min_margin']:.3f}; 0.5 = centred)",
             "",
             f"{'output':<18}{'RMS':>12}{'RMS t<10s':>12}{'RMS steady':>12}{'max|e| steady':>15}"]
    for j, name in enumerate(m["outputs"]):
        lines.append(f"{name + ' [' + _unit(name) + ']':<18}{m['rms_error'][j]:>12.3e}{m['rms_error_transient'][j]:>12.3e}"
                     f"{m['rms_error_steady'][j]:>12.3e}{m['max_abs_error_steady'][j]:>15.3e}")
    lines += ["", f"{'actuator':<18}{'max |τ| [N m]':>14}"]
    for j, name in enumerate(m["actuators"]):
        lines.append(f"{name:<18}{m['max_abs_torque'][j]:>14.3f}")
    rtf = m.get("realtime_factor", float("nan"))
    lines += ["", f"saturated steps: {100 * m['saturation_fraction']:.1f} % · finite: {'yes' if m['finite'] else 'NO'}"
                  f" · real-time factor {rtf:.2f} (wall {m.get('wall_s', float('nan')):.1f} s)"]
    if "state_count" in m:  # a bag: what the loop did
        lines.append(f"loop: {m['state_count']} states, {m['law_ticks']} law ticks, {m['command_count']} commands; "
                     f"{m['zero_effort_ticks']} states at zero effort, {100 * m['late_command_fraction']:.1f} % "
                     f"answered late or not at all; sim time {m['sim_time_s']:.3f} s of {m['scenario_duration_s']:g} s"
                     + ("" if m["complete"] else " — INCOMPLETE"))
    extra = {k: v for k, v in m.items() if k not in _KEYS and k not in LOOP_KEYS}
    if extra:
        lines.append(" · ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in extra.items()))
    return "\n".join(lines)


_KEYS = {"scenario", "controller", "plant", "duration_s", "dt_s", "steps", "outputs", "actuators", "ppf_violations",
         "ppf_min_margin", "rms_error", "rms_error_transient", "rms_error_steady", "max_abs_error_steady",
         "max_abs_torque", "saturation_fraction", "finite", "wall_s", "realtime_factor"}

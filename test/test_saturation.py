"""Saturation of τ_a = D̂⁻¹ τ_ℓ (26): 'scale' keeps the direction of every output's acceleration, 'clip' may not."""

import numpy as np
import pytest

from wmm_control.control.saturation import saturate
from wmm_control.errors import ConfigError
from wmm_control.model import build_robot


def test_scale_preserves_the_output_acceleration_direction_clip_does_not():
    """With D = J M⁻¹ B_a, D·scale(D⁻¹ a) is parallel to a for any demand a; clip can flip a component."""
    r = build_robot("wmm_2_0.xml", [np.pi / 4, np.pi / 4])
    q, v = np.array([2.0, 0.0, 0.0, -np.pi / 4, -np.pi / 4]), np.zeros(4)
    D = r.decoupling(q, v)
    a = np.array([2.0, -20.0, 40.0, 10.0])  # a hard turn plus an arm move (the clockwise start)
    tau_cmd = np.linalg.solve(D, a)
    tau_s, k_s = saturate(tau_cmd, 20.0, "scale")
    tau_c, k_c = saturate(tau_cmd, 20.0, "clip")
    assert np.max(np.abs(tau_s)) == pytest.approx(20.0) and 0 < k_s < 1 and k_c == pytest.approx(k_s)
    assert np.allclose(D @ tau_s, k_s * a)
    acc_clip = D @ tau_c
    assert np.any(np.sign(acc_clip) != np.sign(a))  # the arm is driven the wrong way


def test_unsaturated_commands_pass_unchanged():
    """Below the limit both modes return the command itself and κ = 1."""
    tau = np.array([1.0, -2.0, 3.0])
    for mode in ("clip", "scale"):
        out, k = saturate(tau, [5.0, 5.0, 5.0], mode)
        assert np.array_equal(out, tau) and k == 1.0


def test_unknown_mode_is_refused():
    """A typo in limits.saturation is a ConfigError naming the choices."""
    with pytest.raises(ConfigError, match="clip, scale"):
        saturate(np.array([30.0]), 20.0, "squash")


@pytest.mark.parametrize("mode", ["clip", "scale"])
def test_the_controller_applies_the_mode_of_limits_saturation(mode):
    """The law (52)'s output is saturate(τ_cmd, τ_max, limits.saturation) of its own command, every step."""
    from wmm_control.runner import build_experiment, run
    from wmm_control.scenario import load_scenario

    exp = build_experiment(load_scenario("config/paper_fig5_9.yaml", [f"controller.limits.saturation={mode}",
                                                                      "reference.omega=-0.2"]), duration=0.2)
    ts, m = run(exp, progress=False)
    assert m["saturation_fraction"] > 0.1
    for k in range(0, 200, 7):
        expect, _ = saturate(ts["tau_cmd"][k], 20.0, mode)
        assert np.allclose(ts["tau"][k], expect, rtol=1e-12, atol=1e-12)

"""Live parameters through the standard parameter services (what `ros2 param set` calls): accepted changes
take effect at the next tick, refused ones leave everything untouched and say why."""

import numpy as np
import pytest
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from std_srvs.srv import SetBool

from wmm_control.control import make_controller
from wmm_control.model.robot import build_robot
from wmm_control.nodes.inprocess import InProcessStack
from wmm_control.reference import make_trajectory
from wmm_control.scenario import load_scenario
from wmm_sim.plants import make_plant
from wmm_sim.stepper import SimStepper

pytestmark = pytest.mark.timeout(120)

CONFIG = "config/paper_fig5_9.yaml"
NEW_GAINS = {"gains.kp": [60.0] * 4, "gains.kd": [60.0] * 4}  # still SPR with β1 = 1, β2 = 0.08 (48)


def ask(stack, future):
    assert stack.spin_until(future.done, 10.0), "the parameter service did not answer"
    return future.result()


def client(stack, node):
    c = AsyncParameterClient(stack.probe, node)
    assert c.wait_for_services(10.0)
    return c


def set_params(stack, node, values: dict):
    res = ask(stack, client(stack, node).set_parameters([Parameter(k, value=v) for k, v in values.items()]))
    return res.results


def get_params(stack, node, names):
    res = ask(stack, client(stack, node).get_parameters(list(names)))
    return {n: parameter_value_to_python(v) for n, v in zip(names, res.values)}


def pause(stack, on: bool):
    c = stack.probe.create_client(SetBool, "/wmm_sim/pause")
    assert stack.spin_until(c.service_is_ready, 10.0)
    assert ask(stack, c.call_async(SetBool.Request(data=on))).success
    stack.probe.destroy_client(c)


def paused_after(stack, k: int):
    """Run to state k or beyond, pause, and wait until the controller has answered the held state."""
    assert stack.spin_until(lambda: stack.sim.k >= k)
    pause(stack, True)
    assert stack.spin_until(lambda: stack.controller.ticks == stack.sim.k + 1, 10.0)


def headless_torques(scn, steps: int, change_at: int | None, change: dict):
    """τ applied per step of the headless loop, with ``change`` configured before step ``change_at``."""
    ctl = dict(scn.controller)
    nominal = build_robot(ctl["model.description"], ctl["model.theta_d"], ctl["model.nominal_scale"])
    ctrl, plant = make_controller(ctl, nominal), make_plant(scn.sim)
    traj = make_trajectory(scn.reference, 0, 2)
    desc = nominal.desc
    stepper = SimStepper(plant, mode="lockstep", steps=None, outbox=None, actuators=list(desc.actuators),
                         order=np.arange(desc.p))  # (the sim's one clip)
    out = []
    for k in range(steps):
        if k == change_at:
            ctl.update(change)
            ctrl.configure(ctl)
        tau, _ = ctrl.step(k * plant.dt, plant.q, plant.v, *traj.sample(k * plant.dt))
        out.append(stepper.step(tau))
    return np.array(out)


def test_controller_change_applies_at_the_next_tick():
    """Accepted gains change the law exactly from the next tick on: the run equals the headless run with
    configure() called before that tick, and differs from the run without the change."""
    scn = load_scenario(CONFIG, ["sim.duration=10.0"])
    with InProcessStack(scn) as stack:
        paused_after(stack, 40)
        n = stack.controller.ticks  # the next tick's index
        results = set_params(stack, "wmm_controller", NEW_GAINS)
        assert all(r.successful for r in results), [r.reason for r in results]
        assert get_params(stack, "wmm_controller", ["gains.kp"])["gains.kp"] == [60.0] * 4
        assert stack.controller.ctrl.params["gains.kp"] == [50.0] * 4  # not before the next tick
        pause(stack, False)
        assert stack.spin_until(lambda: stack.sim.k >= n + 40)
        pause(stack, True)
        tau = stack.signal("tau")[:n + 40]
    want = headless_torques(scn, n + 40, n, NEW_GAINS)
    unchanged = headless_torques(scn, n + 40, None, {})
    assert np.max(np.abs(tau - want)) < 1e-9
    assert np.max(np.abs(tau[n + 1:] - unchanged[n + 1:])) > 1e-6  # the change did something
    assert np.max(np.abs(tau[:n] - unchanged[:n])) < 1e-9  # ... and nothing before


@pytest.mark.parametrize("values,reason", [
    ({"gains.kd": [1.0] * 4}, "not SPR"),  # k_d − β1 = 0: (48) fails
    ({"gains.kp": [50.0] * 3}, "expected 4 values"),
    ({"ppf.b": [4.0, -1.0, 2.5, 2.5]}, "expected a value in (0.0, inf]"),
    ({"ppf.a": [0.0, 4.0, 2.5, 2.5]}, "expected a value in (0.0, inf], got 0.0"),
    ({"ppf.mu0": [1e-4] * 4, "ppf.mu_inf": [1e-4] * 4}, "violates (17)"),
    ({"ppf.mu_inf": [2.0] * 4}, "μ∞ ≤ μ0"),
    ({"rate_hz": 500.0}, "read-only"),
    ({"nn.hidden": 8}, "read-only"),
    ({"nn.kn": "strong"}, "Wrong parameter type"),
    ({"arc.gamma_alpha": [0.25]}, "expected 2 values"),
])
def test_controller_refuses_bad_changes_with_the_reason(values, reason):
    """Each refusal names its cause; the parameter, the law and the run are untouched."""
    scn = load_scenario(CONFIG, ["sim.duration=10.0"])
    with InProcessStack(scn) as stack:
        paused_after(stack, 20)
        before = dict(stack.controller.ctrl.params)
        res = ask(stack, client(stack, "wmm_controller").set_parameters_atomically(
            [Parameter(k, value=v) for k, v in values.items()])).result
        assert not res.successful
        assert reason in res.reason, res.reason
        now = get_params(stack, "wmm_controller", list(values))
        assert all(now[k] == scn.controller[k] for k in values)
        pause(stack, False)
        assert stack.spin_until(lambda: stack.controller.ticks >= 30)
        assert stack.controller.ctrl.params == before


def test_atomic_sets_are_all_or_nothing_and_ros2_cli_values_are_normalised():
    """A set with one bad value changes nothing; an integer for a double (`ros2 param set … nn.kn 2`) and
    an untyped empty list (`… gains.beta1 "[]"`, which ros2 sends as a bool array) are accepted."""
    scn = load_scenario(CONFIG, ["sim.duration=10.0"])
    with InProcessStack(scn) as stack:
        paused_after(stack, 10)
        c = client(stack, "wmm_controller")
        res = ask(stack, c.set_parameters_atomically([Parameter("gains.kp", value=[60.0] * 4),
                                                      Parameter("gains.kd", value=[1.0] * 4)])).result
        assert not res.successful
        assert get_params(stack, "wmm_controller", ["gains.kp"])["gains.kp"] == [50.0] * 4
        results = set_params(stack, "wmm_controller", {"nn.kn": 2})
        assert results[0].successful, results[0].reason
        results = ask(stack, c.set_parameters([Parameter("gains.beta1", Parameter.Type.BOOL_ARRAY, []),
                                               Parameter("gains.beta2", Parameter.Type.BOOL_ARRAY, [])])).results
        assert all(r.successful for r in results), [r.reason for r in results]
        got = get_params(stack, "wmm_controller", ["nn.kn", "gains.beta1"])
        assert got == {"nn.kn": 2.0, "gains.beta1": []}
        pause(stack, False)
        assert stack.spin_until(lambda: stack.controller.ticks >= 20)
        assert stack.controller.ctrl.params["nn.kn"] == 2.0
        assert np.allclose(stack.controller.ctrl.gains.beta1, 1.0)  # derived: k_p / k_d (48)


def test_reference_change_publishes_a_new_window():
    """A new radius is accepted and the controller's window carries it at once; a bad length is refused."""
    scn = load_scenario(CONFIG, ["sim.duration=10.0"])
    with InProcessStack(scn) as stack:
        paused_after(stack, 10)
        windows = stack.reference.windows
        results = set_params(stack, "wmm_reference", {"radius": 2.5})
        assert results[0].successful, results[0].reason
        assert stack.reference.windows == windows + 1
        assert stack.spin_until(lambda: np.allclose(np.hypot(*stack.controller.window.Y[:, :2].T), 2.5), 5.0)
        results = set_params(stack, "wmm_reference", {"arm_targets": [0.1, 0.2, 0.3]})
        assert not results[0].successful and "expected 2 angles" in results[0].reason
        results = set_params(stack, "wmm_reference", {"preview_s": 0.001})
        assert not results[0].successful and "preview_s" in results[0].reason


def test_reference_shape_changes_live_one_parameter_at_a_time():
    """points, then shape = polyline: both accepted (only the chosen shape's parameters are checked) and the
    window carries the polyline; odd-length points for the polyline are refused with the reason, unchanged."""
    scn = load_scenario(CONFIG, ["sim.duration=10.0"])
    with InProcessStack(scn) as stack:
        paused_after(stack, 10)
        results = set_params(stack, "wmm_reference", {"points": [2.0, 0.0, 2.0, 2.0], "shape": "polyline"})
        assert all(r.successful for r in results), [r.reason for r in results]
        assert type(stack.reference.trajectory).__name__ == "Polyline"
        assert stack.spin_until(lambda: np.allclose(stack.controller.window.Y[:, 0], 2.0), 5.0)  # x = 2 on it
        results = set_params(stack, "wmm_reference", {"points": [2.0, 0.0, 2.0]})
        assert not results[0].successful and "points: expected at least 2 points of 2" in results[0].reason
        assert get_params(stack, "wmm_reference", ["points"]) == {"points": [2.0, 0.0, 2.0, 2.0]}
        results = set_params(stack, "wmm_reference", {"shape": "waypoints"})  # the default times: 5, not 2
        assert not results[0].successful and "times: expected 2 times" in results[0].reason
        c = client(stack, "wmm_reference")  # both at once: one candidate, checked as a whole
        res = ask(stack, c.set_parameters_atomically([Parameter("shape", value="waypoints"),
                                                      Parameter("times", value=[0.0, 5.0])])).result
        assert res.successful, res.reason
        assert type(stack.reference.trajectory).__name__ == "Waypoints"


def test_sim_torque_limit_can_be_lowered_live():
    """limits.torque lowered on the sim caps the applied effort from the next step; raising it above the
    plant's start-up saturation is refused."""
    scn = load_scenario(CONFIG, ["sim.duration=10.0"])
    with InProcessStack(scn) as stack:
        paused_after(stack, 5)
        assert np.max(np.abs(stack.sim.stepper.tau_applied)) == pytest.approx(20.0)  # saturated at the start
        results = set_params(stack, "wmm_sim", {"limits.torque": 5.0})
        assert results[0].successful, results[0].reason
        pause(stack, False)
        k = stack.sim.k
        assert stack.spin_until(lambda: stack.sim.k >= k + 5)
        assert np.max(np.abs(stack.sim.stepper.tau_applied)) == pytest.approx(5.0)
        results = set_params(stack, "wmm_sim", {"limits.torque": 30.0})
        assert not results[0].successful and "only be lowered" in results[0].reason
        results = set_params(stack, "wmm_sim", {"mode": "realtime"})
        assert not results[0].successful and "read-only" in results[0].reason

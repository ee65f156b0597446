"""Live limits stay within the robot (docs/safety.md): a ``limits.torque`` above the robot file's rating, set live
through the parameter services, is accepted capped at the rating (with a WARN on /rosout), and
the controller never publishes an effort beyond it; gains beyond their finite upper bound (params.GAIN_MAX) are
refused with a reason, with no overflow warning anywhere on the way (the SPR check (48) stays finite)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from rcl_interfaces.msg import Log
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool

from wmm_control import topics
from wmm_control.control import PIDGains, make_controller
from wmm_control.control.loop import ControlLoop
from wmm_control.errors import ConfigError
from wmm_control.model.robot import build_robot
from wmm_control.nodes.inprocess import InProcessStack
from wmm_control.params import GAIN_MAX
from wmm_control.scenario import load_scenario

pytestmark = pytest.mark.timeout(180)

CONFIG = "config/paper_fig5_9.yaml"
HUGE = 1e9  # [N m] far above every rating (20 N m in every robot file of wmm_sim/models)


def _answer(stack, future, what: str):
    assert stack.spin_until(future.done, 30.0), f"{what}: no answer"
    return future.result()


def _pause(stack, client, on: bool) -> None:
    assert _answer(stack, client.call_async(SetBool.Request(data=on)), "pause").success


def test_a_live_torque_limit_above_the_rating_is_capped_there():
    """limits.torque = 1e9 set live on the controller at the saturated start of the paper scenario: accepted,
    a WARN on /rosout names the rating; every effort published on joint_commands afterwards is within ±rating."""
    scn = load_scenario(CONFIG, ["sim.duration=10.0"])
    with InProcessStack(scn) as stack:
        efforts: list[np.ndarray] = []
        stack.probe.create_subscription(JointState, topics.JOINT_COMMANDS,
                                        lambda m: efforts.append(np.array(m.effort)), 10000)
        logs: list[Log] = []
        stack.probe.create_subscription(Log, "/rosout", logs.append, 1000)
        pause = stack.probe.create_client(SetBool, "/wmm_sim/pause")
        params = AsyncParameterClient(stack.probe, "wmm_controller")
        assert params.wait_for_services(10.0) and stack.spin_until(pause.service_is_ready, 10.0)
        assert stack.spin_until(lambda: stack.sim.k >= 3)
        _pause(stack, pause, True)
        res = _answer(stack, params.set_parameters([Parameter("limits.torque", value=HUGE)]), "set").results[0]
        assert res.successful, res.reason
        assert stack.spin_until(lambda: any(m.level == Log.WARN and "capped at" in m.msg and m.name == "wmm_controller"
                                            for m in logs), 30.0), [m.msg for m in logs]
        n = len(efforts)
        _pause(stack, pause, False)
        assert stack.spin_until(lambda: len(efforts) >= n + 300, 60.0)
        rating = min(stack.controller.nominal.desc.ctrl_limit)
        after = np.abs(np.array(efforts[n:]))
        assert np.max(after) <= rating, f"published up to {np.max(after):g} N m (rating {rating:g})"
        assert np.max(after) == pytest.approx(rating)  # (the start saturates: the cap is what limits it)


def test_a_gain_beyond_its_bound_is_refused_live_without_an_overflow_warning():
    """gains.kp = 1e308 (once accepted, with an overflow RuntimeWarning in the SPR check (48)): refused with the
    range as the reason, no warning; the largest allowed gain is answered without a warning too."""
    scn = load_scenario(CONFIG, ["sim.duration=10.0"])
    with InProcessStack(scn) as stack, warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        params = AsyncParameterClient(stack.probe, "wmm_controller")
        assert params.wait_for_services(10.0)
        assert stack.spin_until(lambda: stack.sim.k >= 3)
        for name in ("gains.kp", "gains.ki", "gains.kd", "gains.beta1", "gains.beta2"):
            for value in (1e308, GAIN_MAX * (1 + 1e-9)):
                res = _answer(stack, params.set_parameters([Parameter(name, value=[value] * 4)]), name).results[0]
                assert not res.successful and "expected a value in" in res.reason, (name, value, res.reason)
            res = _answer(stack, params.set_parameters([Parameter(name, value=[GAIN_MAX] * 4)]), name).results[0]
            assert res.successful or res.reason, name  # (SPR (48) or not, with the other gains as they are)
            if res.successful and scn.controller[name]:
                res = _answer(stack, params.set_parameters([Parameter(name, value=scn.controller[name])]), name)
                assert res.results[0].successful, res.results[0].reason
        k = stack.sim.k
        assert stack.spin_until(lambda: stack.sim.k >= k + 50, 60.0), "the run did not go on"
    overflow = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
    assert not overflow, overflow


def _core(limit: float):
    scn = load_scenario(CONFIG, [f"controller.limits.torque={limit!r}"])
    ctl = dict(scn.controller)
    nominal = build_robot(ctl["model.description"], ctl["model.theta_d"], ctl["model.nominal_scale"])
    return ctl, nominal, make_controller(ctl, nominal)


def test_the_law_saturates_at_the_rating_at_start_and_after_a_live_set():
    """The core: both laws saturate at min(limits.torque, the rating), from start-up and after
    ControlLoop.validate/accept of a limit above the rating; a limit below the rating is kept as it is."""
    ctl, nominal, ctrl = _core(HUGE)
    rating = min(nominal.desc.ctrl_limit)
    assert ctrl.tau_max == rating
    for law in ("neural_ppf", "passivity_arc"):
        ctrl = make_controller({**ctl, "controller": law, "limits.torque": 5.0}, nominal)
        assert ctrl.tau_max == 5.0
        loop = ControlLoop(ctrl, outputs=nominal.outputs.output_names, nq=nominal.desc.nq, mode="lockstep",
                           period_ns=1_000_000, outbox=None)
        cand = {**ctl, "controller": law, "limits.torque": HUGE}
        loop.validate(cand, {"limits.torque"})
        loop.accept(cand)
        q = np.zeros(nominal.desc.nq)
        q[:2] = 5.0  # far from the circle: saturated
        tau, _ = loop.law_step(0.0, q, np.zeros(nominal.p), np.zeros(nominal.p), np.zeros(nominal.p),
                               np.zeros(nominal.p))
        assert ctrl.tau_max == rating and np.max(np.abs(tau)) <= rating, (law, tau)


@pytest.mark.parametrize("kp,ki,kd,beta", [(1e308, 4.0, 50.0, ()), (50.0, 4.0, 5e-324, ()),
                                           (50.0, 4.0, 50.0, (1e308, 0.08)), (GAIN_MAX * 2, 4.0, 50.0, ())])
def test_pid_gains_beyond_the_bound_are_refused_without_a_warning(kp, ki, kd, beta):
    """PIDGains (what configure builds): a gain or a β beyond GAIN_MAX, given or derived (β1 = k_p/k_d with a
    tiny k_d), is a ConfigError naming the bound; no RuntimeWarning."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ConfigError, match="GAIN_MAX|not SPR"):
            PIDGains.build([kp], [ki], [kd], beta[:1], beta[1:])

"""Every request answered (docs/ros_interface.md, "Requests under bursts"): a burst of parameter calls and of the
sim's pause/step/reset calls, issued without waiting, gets an answer for every call (accepted or refused with a
reason); a request that cannot get the sim's lock in time is refused "busy", never left unanswered.

The waits are on the futures with a generous bound (no timed assertion): with rclpy's default service depth of
10 on the sim's services, 337 of the 370 calls below were never answered at all."""

from __future__ import annotations

import threading

import pytest
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import SetBool, Trigger

from wmm_control.nodes.inprocess import InProcessStack
from wmm_control.scenario import load_scenario
from wmm_sim.fair_lock import FairLock
from wmm_sim.nodes.services import LockedServices

pytestmark = pytest.mark.timeout(400)

CONFIG = "config/paper_fig5_9.yaml"
PARAM_BURST = 500
SERVICE_BURST = 370
ANSWER_WAIT_S = 120.0  # [s, wall] generous: the bursts below are answered in about 1 s here
# The client's side must hold the burst too: its request writer and response reader drop beyond their depth.
CLIENT_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)


def _all_answered(stack, futures) -> int:
    stack.spin_until(lambda: all(f.done() for f in futures), ANSWER_WAIT_S)
    return sum(1 for f in futures if f.done())


@pytest.fixture(scope="module")
def stack():
    with InProcessStack(load_scenario(CONFIG, ["sim.duration=1000.0"])) as s:
        assert s.spin_until(lambda: s.sim.k >= 5)
        yield s


def test_the_services_are_as_deep_as_the_bursts(stack):
    """The request queues the bursts rely on: the sim's services and the controller's parameter services (rcl's
    own get_type_description is not one of them)."""
    ours = {"pause", "step", "reset", "describe_parameters", "get_parameters", "get_parameter_types",
            "list_parameters", "set_parameters", "set_parameters_atomically"}
    checked = 0
    for node, burst in ((stack.sim, SERVICE_BURST), (stack.controller, PARAM_BURST)):
        for srv in node.services:
            if srv.service_name.rsplit("/", 1)[-1] in ours:
                qos, checked = srv.qos_profile, checked + 1
                assert qos.history == HistoryPolicy.KEEP_ALL or qos.depth >= burst, (srv.service_name, qos.depth)
    assert checked == 3 + 6 + 6


def test_a_burst_of_parameter_calls_is_answered(stack):
    """500 get/set calls on the controller issued at once: every one answered; a bad value refused with a reason."""
    client = AsyncParameterClient(stack.probe, "wmm_controller", qos_profile=CLIENT_QOS)
    assert client.wait_for_services(10.0)
    futures = []
    for i in range(PARAM_BURST // 2):
        futures.append(client.set_parameters([Parameter("nn.kn", value=(1.0, -1.0)[i % 2])]))
        futures.append(client.get_parameters(["nn.kn"]))
    assert _all_answered(stack, futures) == len(futures)
    sets = [f.result().results[0] for f in futures[0::2]]
    assert all(r.successful for r in sets[0::2]) and not any(r.successful for r in sets[1::2])
    assert all(r.reason for r in sets[1::2])
    assert all(len(f.result().values) == 1 for f in futures[1::2])


def test_a_burst_of_pause_step_reset_calls_is_answered(stack):
    """370 pause/step/reset calls issued at once: every one answered (success, or refused with a message)."""
    calls = [(stack.probe.create_client(SetBool, "/wmm_sim/pause", qos_profile=CLIENT_QOS), SetBool.Request),
             (stack.probe.create_client(Trigger, "/wmm_sim/step", qos_profile=CLIENT_QOS), Trigger.Request),
             (stack.probe.create_client(Trigger, "/wmm_sim/reset", qos_profile=CLIENT_QOS), Trigger.Request)]
    for client, _ in calls:
        assert stack.spin_until(client.service_is_ready, 10.0)
    futures = []
    for i in range(SERVICE_BURST):
        client, request = calls[i % 3]
        futures.append(client.call_async(request(data=bool(i % 2)) if request is SetBool.Request else request()))
    assert _all_answered(stack, futures) == len(futures)
    for f in futures:
        res = f.result()
        assert res.success or res.message, "refused without a reason"
    assert any(f.result().success for f in futures[1::3])  # (some steps while paused)


def test_a_request_that_cannot_get_the_lock_is_refused_busy():
    """The lock held elsewhere (a step that does not end): the first request is refused "busy" after the wait,
    the next at once, with the count; once the lock is free, requests are served again."""
    lock, taken, free = FairLock(), threading.Event(), threading.Event()

    def hold():
        with lock:
            taken.set()
            free.wait(60.0)

    holder = threading.Thread(target=hold)
    holder.start()
    taken.wait(10.0)
    served = LockedServices(lock, wait_s=0.05)
    pause = served.wrap(lambda req, res: (setattr(res, "success", True), res)[1])
    try:
        first, second = pause(SetBool.Request(), SetBool.Response()), pause(SetBool.Request(), SetBool.Response())
    finally:
        free.set()
        holder.join()
    assert not first.success and first.message.startswith("busy:") and "1 requests refused" in first.message
    assert not second.success and "2 requests refused" in second.message
    assert pause(SetBool.Request(), SetBool.Response()).success

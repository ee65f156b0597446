"""The sim node's wiring, through DDS only: a probe node in the same context plays the controller (reads the
states with their publication sequence numbers, publishes commands) and the operator (calls ~/pause, ~/step,
~/reset, reads /diagnostics). What the stepper decides is tested on the stepper itself (test_sim_stepper.py);
here: the start over the graph, that commands reach the stepper, that the services answer with the stepper's
answers, and that /diagnostics carries the stepper's report and refusal counters."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger

from wmm_control import topics
from wmm_control.nodes import qos
from wmm_control.wire import JointCommandEncoder, StateDecoder
from wmm_control.nodes.ros_params import to_overrides
from wmm_control.nodes.spin import make_executor
from wmm_control.scenario import load_scenario
from wmm_sim.nodes.sim_outbox import LEVELS

pytestmark = pytest.mark.timeout(60)

CONFIG = "config/paper_fig5_9.yaml"


class Probe:
    """A test node as the sim's controller and operator: ``states`` the (stamp [ns], sequence number) of every
    joint_states message received, ``reports`` every /diagnostics status of the sim."""

    def __init__(self, ctx) -> None:
        from wmm_sim.nodes.sim_node import SimNode

        scn = load_scenario(CONFIG, ["sim.plant=ideal", "sim.duration=0.0"])
        self.sim = SimNode(context=ctx, parameter_overrides=to_overrides(scn.sim))
        self.node = rclpy.create_node("probe_controller", context=ctx)
        desc = self.sim.plant.robot.desc
        self.decoder = StateDecoder(desc)
        self.encoder = JointCommandEncoder(np.arange(desc.p), list(desc.actuators))
        self.states: list[tuple[int, int]] = []
        self.reports = []
        self.node.create_subscription(JointState, topics.JOINT_STATES, self._on_state, qos.STATE_QOS, raw=True)
        self.node.create_subscription(Odometry, topics.ODOM, lambda m: None, qos.STATE_QOS, raw=True)
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, lambda m: self.reports.extend(
            s for s in m.status if s.hardware_id == "wmm_sim"), qos.DIAGNOSTICS_QOS)
        self.commands = self.node.create_publisher(JointState, topics.JOINT_COMMANDS, qos.COMMAND_QOS)
        self.arrays = self.node.create_publisher(Float64MultiArray, topics.COMMANDS, qos.COMMAND_QOS)
        self.executor = make_executor(ctx)
        self.executor.add_node(self.sim)
        self.executor.add_node(self.node)

    def _on_state(self, buf: bytes, info) -> None:
        assert self.decoder.read_joint_states(buf) is None
        self.states.append((self.decoder.js_ns, info["publication_sequence_number"]))

    def spin_until(self, done, timeout: float = 10.0) -> bool:
        end = time.monotonic() + timeout
        while not done() and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)
        return bool(done())

    def answer(self, tau) -> None:
        """The command answering the last state received (its stamp, the echo of its sequence number)."""
        t_ns, seq = self.states[-1]
        self.commands.publish(self.encoder.encode(t_ns, seq, np.asarray(tau, dtype=float)))

    def call(self, srv_type, name: str, request):
        client = self.node.create_client(srv_type, name)
        assert self.spin_until(client.service_is_ready), f"{name} not available"
        future = client.call_async(request)
        assert self.spin_until(future.done), f"{name} did not answer"
        self.node.destroy_client(client)
        return future.result()

    def report(self) -> tuple[int, str, dict]:
        """The sim's next /diagnostics status, received over DDS."""
        n = len(self.reports)
        self.sim.publish_diagnostics()
        assert self.spin_until(lambda: len(self.reports) > n)
        status = self.reports[-1]
        return status.level, status.message, {kv.key: kv.value for kv in status.values}

    def close(self) -> None:
        self.executor.shutdown()
        self.sim.destroy_node()
        self.node.destroy_node()


@pytest.fixture
def probe(context):
    p = Probe(context)
    try:
        assert p.spin_until(lambda: p.sim.started and p.states), "the sim did not start"
        yield p
    finally:
        p.close()


def test_commands_over_dds_step_the_sim_and_refusals_show_on_diagnostics(probe):
    sim, dt = probe.sim, probe.sim.dt_ns
    assert probe.states == [(0, 1)]  # the state of t = 0, the first joint_states sample
    probe.answer([1.0] * 4)
    assert probe.spin_until(lambda: len(probe.states) == 2) and probe.states[-1] == (dt, 2) and sim.k == 1
    probe.commands.publish(probe.encoder.encode(dt, 2, np.array([math.nan, 0.0, 0.0, 0.0])))
    probe.arrays.publish(Float64MultiArray(data=[1.0, 2.0, 3.0, 4.0]))  # off the lockstep path
    assert probe.spin_until(lambda: sum(sim.rejected.values()) == 2)
    level, message, values = probe.report()
    assert values["rejected/command_nonfinite"] == "1" and values["rejected/command_array_in_lockstep"] == "1"
    own = sim.stepper.report(time.monotonic())  # (its loop statistics: since the node's report)
    assert (level, message) == (LEVELS[own[0]], own[1]) == (DiagnosticStatus.OK, "running")
    assert (values["mode"], values["plant"], values["steps"], values["sim_time_s"]) == \
        ("lockstep", "ideal", "1", "0.001000")
    assert {k for k, _ in own[2]} | {"mode", "plant", "realtime_factor"} <= set(values)
    assert sim.k == 1  # nothing refused stepped the plant


def test_pause_step_and_reset_answer_over_dds(probe):
    sim, dt = probe.sim, probe.sim.dt_ns
    res = probe.call(Trigger, "/wmm_sim/step", Trigger.Request())
    assert not res.success and res.message.startswith("not paused")
    res = probe.call(SetBool, "/wmm_sim/pause", SetBool.Request(data=True))
    assert res.success and res.message == "paused at t = 0.000000 s"
    probe.answer([1.0] * 4)  # held while paused
    probe.spin_until(lambda: False, 0.3)
    assert sim.k == 0 and len(probe.states) == 1
    assert probe.report()[1] == "paused"
    res = probe.call(Trigger, "/wmm_sim/step", Trigger.Request())
    assert res.success and res.message == "stepped to t = 0.001000 s"
    assert probe.spin_until(lambda: len(probe.states) == 2) and probe.states[-1][0] == dt and sim.k == 1
    res = probe.call(Trigger, "/wmm_sim/reset", Trigger.Request())
    assert res.success and res.message == "reset to q0, t = 0" and sim.k == 0
    assert probe.spin_until(lambda: len(probe.states) == 3) and probe.states[-1][0] == 0  # t = 0 offered again
    res = probe.call(SetBool, "/wmm_sim/pause", SetBool.Request(data=False))
    assert res.success and res.message == "running"
    probe.answer([0.0] * 4)
    assert probe.spin_until(lambda: sim.k == 1)
    assert probe.report()[2]["events/resets"] == "1"

"""Protocol v2 rules at node level, in-process: parameters that cannot change live are refused through rclpy's own
parameter client (use_sim_time included), and the recorder refuses bad clocks, bad stamps and a second writer's
state without raising, recording the rest and counting the refusals in the bag's metadata."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from wmm_control.nodes.controller_node import ControllerNode
from wmm_control.nodes.reference_node import ReferenceNode
from wmm_control.nodes.ros_params import to_overrides
from wmm_control.scenario import load_scenario

pytestmark = pytest.mark.timeout(120)

CONFIG = "config/paper_fig5_9.yaml"
DT_NS = 1_000_000


def _spin_until(executor, done, timeout_s=10.0):
    end = time.monotonic() + timeout_s
    while not done() and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.02)
    return done()


@pytest.mark.parametrize("factory,section", [(ControllerNode, "controller"), (ReferenceNode, "reference")])
def test_use_sim_time_and_fixed_parameters_are_refused_live(context, factory, section):
    """`ros2 param set /wmm_controller use_sim_time false` used to be accepted and silently stop control."""
    scn = load_scenario(CONFIG, [])
    node = factory(context=context, parameter_overrides=to_overrides(getattr(scn, section)))
    client_node = rclpy.create_node("param_client", context=context)
    ex = rclpy.executors.SingleThreadedExecutor(context=context)
    ex.add_node(node)
    ex.add_node(client_node)
    try:
        client = AsyncParameterClient(client_node, node.get_name())
        assert _spin_until(ex, client.services_are_ready)
        fut = client.set_parameters([Parameter("use_sim_time", value=False)])
        assert _spin_until(ex, fut.done)
        (res,) = fut.result().results
        assert not res.successful and "use_sim_time" in res.reason
        assert node.get_parameter("use_sim_time").value is True
        fixed = "rate_hz" if section == "controller" else "model.description"
        value = 500.0 if section == "controller" else "wmm_2_1.xml"
        fut = client.set_parameters([Parameter(fixed, value=value)])
        assert _spin_until(ex, fut.done)
        assert not fut.result().results[0].successful  # read-only (rclpy's own check)
        fut = client.set_parameters([Parameter("use_sim_time", value=True)])  # no change: refused too (read-only)
        assert _spin_until(ex, fut.done) and not fut.result().results[0].successful
    finally:
        ex.shutdown()
        node.destroy_node()
        client_node.destroy_node()


def test_recorder_refuses_bad_clocks_stamps_and_foreign_states_without_raising(context, tmp_path):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from wmm_control.bag.recorder_node import RecorderNode

    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types

    def clock(sec, nsec):
        return bytes(ts.serialize_cdr(T["rosgraph_msgs/msg/Clock"](T["builtin_interfaces/msg/Time"](sec, nsec)),
                                      "rosgraph_msgs/msg/Clock"))

    def js(sec, nsec):
        return bytes(ts.serialize_cdr(T["sensor_msgs/msg/JointState"](
            T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](sec, nsec), ""), ["a"], np.zeros(1),
            np.zeros(1), np.zeros(1)), "sensor_msgs/msg/JointState"))

    bag = tmp_path / "bag"
    node = RecorderNode(context=context, parameter_overrides=[Parameter("output", value=str(bag)),
                                                               Parameter("param_nodes", value=["nobody"])])
    node._subscribe("/clock", "rosgraph_msgs/msg/Clock")
    info = lambda src, seq: {"source_timestamp": src, "publication_sequence_number": seq}  # noqa: E731
    seq = {"clock": 10, "js": 20}  # the partner's writers number their samples on their own

    def partner(topic, key, data, src):
        seq[key] += 1
        node.on_message(topic, data, info(src, seq[key]))

    for k in range(5):  # the partner: clock and state of steps 0..4
        partner("/clock", "clock", clock(0, k * DT_NS), 1000 * k)
        partner("/joint_states", "js", js(0, k * DT_NS), 1000 * k + 1)
        if k == 2:  # the rogue, mid-run: another writer, numbering from 1 (the recorder checks the writer first)
            node.on_message("/clock", clock(-5, 0), info(1000 * k + 2, 1))
            node.on_message("/clock", b"\x00\x01\x00\x00\x07\x00", info(1000 * k + 3, 2))
            node.on_message("/clock", clock(0, 999 * DT_NS), info(1000 * k + 4, 3))  # a valid time
            node.on_message("/joint_states", js(0, 2 * DT_NS), info(1000 * k + 5, 1))
        if k == 3:  # the partner's own bad messages: refused by content, the rest goes on
            partner("/clock", "clock", b"\x00\x01\x00\x00\x07\x00", 1000 * k + 6)
            partner("/joint_states", "js", js(-1, 0), 1000 * k + 7)
            partner("/joint_states", "js", js(0, 4_000_000_000), 1000 * k + 8)
    node.finish()
    custom = yaml_custom(bag)
    assert json.loads(custom["wmm.foreign"]) == {"/clock": 3, "/joint_states": 1}
    assert json.loads(custom["wmm.refused"]) == {"/clock: clock_malformed": 1, "/joint_states: bad_stamp": 2}
    assert json.loads(custom["wmm.lost"]) == {}  # the refused messages of the partner are not losses
    with AnyReader([bag]) as reader:
        got = {c.topic: [] for c in reader.connections}
        for conn, t, _ in reader.messages():
            got[conn.topic].append(t)
    assert got["/clock"] == [k * DT_NS for k in range(5)] and got["/joint_states"] == [k * DT_NS for k in range(5)]
    node.destroy_node()


def yaml_custom(bag):
    import yaml

    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return meta["custom_data"]

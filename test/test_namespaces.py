"""Namespaces and several robots on one domain: every topic the stack owns is relative, so `-r __ns:=/robot1`
moves a whole stack; /clock is remapped per stack; the shipped params files (`/**/<node>` sections) apply under any
namespace. Two demos at once, /robot1 and /robot2 with different circles: both complete, each equal to its own
headless run, and no message crosses (each bag holds its own namespace's streams only, no foreign writer)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader

from wmm_control.bag.reader import read_metadata

pytestmark = pytest.mark.timeout(300)

BIN = Path(sys.executable).parent
CONFIG = Path("config/default.yaml").resolve()
GLOBAL = {"/rosout", "/parameter_events"}


def test_two_robots_on_one_domain(tmp_path, private_domain):
    runs = {"robot1": ["--set", "reference.radius=2.0"],
            "robot2": ["--set", "reference.radius=1.5", "--set", "reference.omega=-0.25"]}
    procs = {ns: subprocess.Popen([str(BIN / "wmm"), "demo", "--namespace", ns, "--duration", "2", "--no-figures",
                                   "--check-headless", "--out", str(tmp_path / ns), *extra],
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=dict(os.environ))
             for ns, extra in runs.items()}
    outs = {ns: p.communicate(timeout=280)[0] for ns, p in procs.items()}
    radii = {}
    for ns, out in outs.items():
        assert procs[ns].returncode == 0, out[-2000:]
        assert "headless check: max relative difference" in out and "; differ:" not in out, out[-800:]
        bag = tmp_path / ns / "bag"
        meta = read_metadata(bag)
        custom = meta["custom_data"]
        assert custom["wmm.namespace"] == f"/{ns}"
        assert json.loads(custom["wmm.foreign"]) == {} and json.loads(custom["wmm.lost"]) == {}
        end = json.loads(custom["wmm.end_of_run"])  # the announcement names the root-namespace streams
        pub = end["published"]  # (a re-offered state is published again: at least one per step)
        assert set(pub) == {"/clock", "/joint_states", "/odom", "/wmm_sim/applied"} and pub["/clock"] == 2000
        assert pub["/wmm_sim/applied"] == 2000 and end["missing"] == ""
        assert pub["/joint_states"] == pub["/odom"] >= 2000
        topics = {t["topic_metadata"]["name"] for t in meta["topics_with_message_count"]}
        assert {f"/{ns}/clock", f"/{ns}/joint_states", f"/{ns}/odom", f"/{ns}/wmm_controller/joint_commands"} <= topics
        assert all(t.startswith(f"/{ns}/") or t in GLOBAL for t in topics), topics
        with open(next(bag.glob("*.mcap")), "rb") as f:  # every message of the bag on this robot's topics
            seen = {c.topic for _, c, _ in make_reader(f).iter_messages()}
        assert all(t.startswith(f"/{ns}/") or t in GLOBAL for t in seen)
        metrics = json.loads((tmp_path / ns / "metrics.json").read_text())
        radii[ns] = metrics["rms_error"]
    assert radii["robot1"] != radii["robot2"]  # two different experiments ran


def test_shipped_params_file_applies_under_a_namespace(tmp_path, private_domain):
    """config/default.yaml's `/**/wmm_controller` section reaches a controller started under /r1 (nominal_scale
    0.8, β1 from the file), read back through its parameter services."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import parameter_value_to_python
    from rclpy.parameter_client import AsyncParameterClient

    proc = subprocess.Popen([str(BIN / "controller_node"), "--ros-args", "-r", "__ns:=/r1", "--params-file",
                             str(CONFIG)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        probe = rclpy.create_node("probe", context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(probe)
        client = AsyncParameterClient(probe, "/r1/wmm_controller")
        assert client.wait_for_services(60.0), "the namespaced controller has no parameter services"
        fut = client.get_parameters(["model.nominal_scale", "gains.beta1"])
        ex.spin_until_future_complete(fut, timeout_sec=10.0)
        values = [parameter_value_to_python(v) for v in fut.result().values]
        assert values[0] == 0.8 and list(values[1]) == [1.0, 1.0, 1.0, 1.0]
        ex.shutdown()
        probe.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
        proc.send_signal(2)
        proc.communicate(timeout=30)
    assert proc.returncode == 0


def test_second_clock_publisher_error_names_the_remap_a_namespaced_stack_needs(context):
    """A namespaced sim that kept the global /clock (no `-r /clock:=/robot2/clock`) beside a sim in the root
    namespace: the error every node reports names both and gives the remap for /robot2 (the README's, and `wmm
    demo --namespace robot2`); two root-namespace sims get no remap advice; a remapped /robot2 sim is no error."""
    import time

    import rclpy
    from rosgraph_msgs.msg import Clock

    from wmm_control.nodes.graph import clock_error, clock_publishers

    def node(name, ns, remap=None):
        args = ["--ros-args", "-r", f"/clock:={remap}"] if remap else None
        n = rclpy.create_node(name, namespace=ns, context=context, cli_args=args)
        n.create_publisher(Clock, "/clock", 1)
        return n

    def error_once(probe, publishers):  # the graph cache follows asynchronously
        deadline = time.monotonic() + 10.0
        while clock_publishers(probe) != publishers and time.monotonic() < deadline:
            time.sleep(0.05)
        assert clock_publishers(probe) == publishers
        return clock_error(probe)

    probe = rclpy.create_node("wmm_probe", context=context)
    root = node("wmm_sim", "/")
    remapped = node("wmm_sim", "/robot3", remap="/robot3/clock")
    assert error_once(probe, ["/wmm_sim"]) == ""  # /robot3 has a clock of its own
    stray = node("wmm_sim", "/robot2")
    err = error_once(probe, ["/robot2/wmm_sim", "/wmm_sim"])
    assert err.startswith("2 publishers of /clock (/robot2/wmm_sim, /wmm_sim): more than one sim on this domain")
    assert "`--ros-args -r __ns:=/robot2 -r /clock:=/robot2/clock` on every node of /robot2" in err
    assert "`wmm demo --namespace robot2`" in err and "/robot3" not in err
    stray.destroy_node()
    twin = node("wmm_sim", "/")
    err = error_once(probe, ["/wmm_sim", "/wmm_sim"])
    assert err == "2 publishers of /clock (/wmm_sim, /wmm_sim): more than one sim on this domain", err
    for n in (probe, root, remapped, twin):
        n.destroy_node()

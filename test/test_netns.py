"""The stack across two "hosts": sim in one network namespace, controller and reference in another, joined
by a veth pair on a private /30 that exists only inside the two namespaces. DDS discovers over that link
(ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET, UDP only so that no shared-memory shortcut bypasses it) and a
lockstep run completes. Needs root (``ip netns``); skipped with the reason otherwise. The namespaces are
deleted in every case (deleting a namespace also deletes its end of the veth pair).
"""

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from helpers import stop

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
CONFIG = REPO / "config" / "paper_fig5_9.yaml"
STEPS = 300
TAG = f"{os.getpid() % 100000}"
NS_SIM, NS_CTL = f"wmm{TAG}s", f"wmm{TAG}c"
VETH_SIM, VETH_CTL = f"wmv{TAG}s", f"wmv{TAG}c"  # interface names: at most 15 characters
SUBNET = f"10.231.{os.getpid() % 250}"  # .1 (sim) and .2 (controller), /30
ENV = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "ROS_STATIC_PEERS": "", "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4",
       "RCUTILS_COLORIZED_OUTPUT": "0"}


def ip(*args, check=True):
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=20, check=check)


@pytest.fixture
def namespaces():
    """Two namespaces joined by a veth pair with addresses and a multicast route; always deleted."""
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root (ip netns add)")
    if shutil.which("ip") is None:
        pytest.skip("the ip command (iproute2) is not installed")
    made = []
    try:
        for ns in (NS_SIM, NS_CTL):
            res = ip("netns", "add", ns, check=False)
            if res.returncode:
                pytest.skip(f"cannot create a network namespace: {res.stderr.strip()}")
            made.append(ns)
        ip("link", "add", VETH_SIM, "netns", NS_SIM, "type", "veth", "peer", "name", VETH_CTL, "netns", NS_CTL)
        for ns, dev, host in ((NS_SIM, VETH_SIM, 1), (NS_CTL, VETH_CTL, 2)):
            ip("-n", ns, "addr", "add", f"{SUBNET}.{host}/30", "dev", dev)
            ip("-n", ns, "link", "set", "lo", "up")
            ip("-n", ns, "link", "set", dev, "up")
            ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", dev)  # SPDP multicast goes out on the veth
        yield
    finally:
        for ns in made:
            ip("netns", "del", ns, check=False)
        left = ip("netns", "list", check=False).stdout
        assert NS_SIM not in left and NS_CTL not in left, f"namespaces left behind: {left}"


def start_in(ns, exe, *ros_args):
    env = {**os.environ, **ENV}
    return subprocess.Popen(["ip", "netns", "exec", ns, str(BIN / exe), "--ros-args", "--params-file", str(CONFIG),
                             *ros_args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True, env=env)


def link_bytes(ns, dev):
    """(rx, tx) bytes of an interface inside a namespace."""
    stats = json.loads(ip("-n", ns, "-s", "-j", "link", "show", dev).stdout)[0]["stats64"]
    return stats["rx"]["bytes"], stats["tx"]["bytes"]


@pytest.mark.timeout(150)
def test_sim_and_controller_in_two_network_namespaces(namespaces):
    """A lockstep run with the sim on one side of the veth and controller + reference on the other: it
    completes, and the closed loop's traffic (at least the state and command streams) crossed the link."""
    rx0, tx0 = link_bytes(NS_SIM, VETH_SIM)
    procs = {}
    try:
        procs["controller"] = start_in(NS_CTL, "controller_node")
        procs["reference"] = start_in(NS_CTL, "reference_node")
        procs["sim"] = start_in(NS_SIM, "sim_node", "-p", f"duration:={STEPS * 0.001}")
        try:
            procs["sim"].wait(timeout=120)
        except subprocess.TimeoutExpired:
            pass
        code, out = stop(procs.pop("sim"))
        logs = {name: stop(p) for name, p in procs.items()}
        procs.clear()
        assert code == 0, out + "".join(o for _, o in logs.values())
        match = re.search(r"finished: (\d+) steps .* (\d+) steps/s", out)
        assert match and int(match.group(1)) == STEPS, out
        for name, (c, o) in logs.items():
            assert c == 0, f"{name} did not exit cleanly:\n{o}"
        rx, tx = link_bytes(NS_SIM, VETH_SIM)
        # per step the sim sends /clock, /joint_states, /odom (> 800 bytes) and receives a command (> 50)
        assert tx - tx0 > STEPS * 800 and rx - rx0 > STEPS * 50, (rx - rx0, tx - tx0)
        print(f"across namespaces: {match.group(2)} steps/s, {tx - tx0} bytes sent, {rx - rx0} received by the sim")
    finally:
        for p in procs.values():
            stop(p, timeout=5.0)

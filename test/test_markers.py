"""The robot in RViz2 / Foxglove: the sim's visualization_msgs/MarkerArray decodes (rclpy's own deserializer), has
one marker per visible geom of the robot file, and its poses follow /odom — the chassis box sits where the robot
file puts it on the chassis, at the pose /odom reports for the same stamp; the reference path and the
end-effector trail grow as the run goes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from visualization_msgs.msg import Marker, MarkerArray

from wmm_control.model.description import load_description
from wmm_control.nodes import qos
from wmm_control.nodes.inprocess import InProcessStack
from wmm_control.scenario import load_scenario
from wmm_control.topics import MARKERS, ODOM
from wmm_sim.viz import RobotGeometry

pytestmark = pytest.mark.timeout(120)


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _yaw(o) -> float:
    return math.atan2(2 * (o.w * o.z + o.x * o.y), 1 - 2 * (o.y * o.y + o.z * o.z))


@pytest.mark.parametrize("config", ["config/paper_fig5_9.yaml", "config/type_3_0.yaml"])
def test_markers_follow_odom(config):
    scn = load_scenario(config, ["sim.duration=1.0", "sim.viz_rate_hz=20.0"])
    desc = load_description(scn.sim["model.description"])
    geo = RobotGeometry(desc)
    m = geo.model
    box = next(g for g in range(m.ngeom) if m.geom(g).name == "chassis_box")
    offset = np.array(m.geom_pos[box])  # in the chassis frame (P_o), from the robot file
    markers, odom = [], {}
    with InProcessStack(scn) as stack:
        stack.probe.create_subscription(MarkerArray, MARKERS, markers.append, 100)
        stack.probe.create_subscription(Odometry, ODOM, lambda o: odom.__setitem__(_ns(o.header.stamp), o),
                                        qos.STATE_QOS)
        assert stack.spin_until(lambda: len(markers) >= 15, 60.0), f"{len(markers)} marker messages"
    assert len(markers[0].markers) == len(geo.names) + 2
    checked = 0
    for arr in markers:
        robot = [mk for mk in arr.markers if mk.ns == "robot"]
        assert [mk.text for mk in robot] == geo.names and all(mk.header.frame_id == "odom" for mk in arr.markers)
        assert {mk.type for mk in robot} <= {Marker.CUBE, Marker.SPHERE, Marker.CYLINDER}
        chassis = next(mk for mk in robot if mk.text == "chassis_box")
        o = odom.get(_ns(chassis.header.stamp))
        if o is None:
            continue
        phi = _yaw(o.pose.pose.orientation)
        x = o.pose.pose.position.x + math.cos(phi) * offset[0] - math.sin(phi) * offset[1]
        y = o.pose.pose.position.y + math.sin(phi) * offset[0] + math.cos(phi) * offset[1]
        assert chassis.pose.position.x == pytest.approx(x, abs=1e-9)
        assert chassis.pose.position.y == pytest.approx(y, abs=1e-9)
        assert _yaw(chassis.pose.orientation) == pytest.approx(phi, abs=1e-9)
        checked += 1
    assert checked >= 10
    path = [mk for mk in markers[-1].markers if mk.ns == "reference_path"][0]
    trail = [mk for mk in markers[-1].markers if mk.ns == "end_effector_trail"][0]
    assert len(path.points) > 10 and len(trail.points) == len(markers)
    assert all(math.isfinite(p.x) and math.isfinite(p.y) for p in path.points + trail.points)

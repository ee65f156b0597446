"""The robot, its reference path and its end-effector trail as ``visualization_msgs/MarkerArray`` (frame ``odom``).

Published by the sim on ``wmm_sim/markers`` (relative: it moves with the node's namespace) for RViz2's MarkerArray
display and Foxglove's 3D panel; the recorder records it, so a bag shows the robot moving. Namespaces:

- ``robot``: one marker per visible geom of the robot file (wmm_sim.viz.RobotGeometry), ids in file order;
- ``reference_path``: P_R's desired path (x_R, y_R of every /reference window seen), a LINE_STRIP;
- ``end_effector_trail``: the end effector's positions at the published states, a LINE_STRIP.

The message is built once; an update writes the poses and the new trail point into it (no per-update objects
but the points of the line strips).
"""

from __future__ import annotations

from collections import deque

import numpy as np
from geometry_msgs.msg import Point
from visualization_msgs.msg import Marker, MarkerArray

from wmm_control.topics import MARKERS, REFERENCE
from wmm_sim.viz import RobotGeometry

__all__ = ["MarkerBuilder", "MARKERS_TOPIC", "TRAIL_POINTS", "PATH_POINTS"]

MARKERS_TOPIC = MARKERS
TRAIL_POINTS = 2000  # end-effector trail length (at 10 Hz: the last 200 s)
PATH_POINTS = 5000  # reference path samples kept
_KIND = {"sphere": Marker.SPHERE, "box": Marker.CUBE, "cylinder": Marker.CYLINDER, "capsule": Marker.CYLINDER,
         "ellipsoid": Marker.SPHERE}


def _line(ns: str, rgba: tuple[float, float, float, float], width: float) -> Marker:
    m = Marker()
    m.header.frame_id = "odom"
    m.ns, m.id, m.type, m.action = ns, 0, Marker.LINE_STRIP, Marker.ADD
    m.pose.orientation.w = 1.0
    m.scale.x = width
    m.color.r, m.color.g, m.color.b, m.color.a = rgba
    return m


class MarkerBuilder:
    """The MarkerArray of one robot file (module docstring); :meth:`update` returns it ready to publish."""

    def __init__(self, geometry: RobotGeometry) -> None:
        self.geometry = geometry
        self.msg = MarkerArray()
        geometry.set_state(np.zeros(geometry.nq))
        self._robot = []
        for i, g in enumerate(geometry.geoms()):
            m = Marker()
            m.header.frame_id = "odom"
            m.ns, m.id, m.type, m.action = "robot", i, _KIND[g.kind], Marker.ADD
            m.scale.x, m.scale.y, m.scale.z = g.scale
            m.color.r, m.color.g, m.color.b, m.color.a = g.rgba
            m.text = g.name
            self._robot.append(m)
        self._path = _line("reference_path", (0.1, 0.7, 0.2, 0.9), 0.01)
        self._trail = _line("end_effector_trail", (0.9, 0.3, 0.1, 0.9), 0.01)
        self._trail_pts: deque = deque(maxlen=TRAIL_POINTS)
        self._path_pts: dict[int, tuple[float, float]] = {}
        self._z = float(geometry.end_effector()[2])
        self.msg.markers = [*self._robot, self._path, self._trail]

    def add_reference(self, t_ns: list[int], x: np.ndarray, y: np.ndarray) -> None:
        """Samples of P_R's desired path (a /reference window: times [ns] and x_R, y_R)."""
        for t, xi, yi in zip(t_ns, x, y):
            self._path_pts[int(t)] = (float(xi), float(yi))
        if len(self._path_pts) > PATH_POINTS:
            for t in sorted(self._path_pts)[:len(self._path_pts) - PATH_POINTS]:
                del self._path_pts[t]
        self._path.points = [Point(x=px, y=py, z=self._z) for _, (px, py) in sorted(self._path_pts.items())]

    def update(self, stamp, q: np.ndarray, wheel_angles: np.ndarray | None) -> MarkerArray:
        """The markers at the plant's state, stamped ``stamp`` (a builtin_interfaces/Time)."""
        geo = self.geometry
        geo.set_state(q, wheel_angles)
        for m, g in zip(self._robot, geo.geoms()):
            m.header.stamp = stamp
            p, o = m.pose.position, m.pose.orientation
            p.x, p.y, p.z = (float(v) for v in g.pos)
            o.w, o.x, o.y, o.z = (float(v) for v in g.quat)
        ee = geo.end_effector()
        self._trail_pts.append(Point(x=float(ee[0]), y=float(ee[1]), z=float(ee[2])))
        self._trail.points = list(self._trail_pts)
        self._path.header.stamp = self._trail.header.stamp = stamp
        return self.msg


class SimMarkers:
    """The sim node's markers: a publisher on ``wmm_sim/markers``, the /reference path, and the schedule —
    lockstep: :meth:`on_state` publishes every ``every``-th state (sim time); realtime: a wall timer at
    ``rate_hz`` publishes the state ``state()`` returns (a copy taken under the sim's lock).

    Parameters
    ----------
    node:
        The sim node.
    robot:
        Its loaded robot (:class:`wmm_control.model.loaded.LoadedRobot`: the robot file the plant simulates).
    rate_hz:
        Markers per second (> 0).
    dt:
        The plant step [s] (lockstep: every = round(1 / (dt rate_hz)) states).
    state:
        Realtime only: () -> (t_ns, q, wheel_angles) of the plant now.
    """

    def __init__(self, node, robot, *, rate_hz: float, dt: float, state=None) -> None:
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from trajectory_msgs.msg import JointTrajectory

        from wmm_control.nodes import qos

        self.builder = MarkerBuilder(RobotGeometry(robot))
        self.every = max(1, int(round(1.0 / (dt * rate_hz))))
        self.pub = node.create_publisher(MarkerArray, MARKERS_TOPIC, QoSProfile(
            depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE))
        node.create_subscription(JointTrajectory, REFERENCE, self._on_reference, qos.REFERENCE_QOS)
        self.published = 0
        self._state = state
        if state is not None:
            from rclpy.clock import Clock, ClockType

            node.create_timer(1.0 / rate_hz, self._on_timer, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _on_reference(self, msg) -> None:
        names = list(msg.joint_names)
        if "x_R" not in names or "y_R" not in names:
            return
        ix, iy = names.index("x_R"), names.index("y_R")
        t0 = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        pts = [(t0 + p.time_from_start.sec * 1_000_000_000 + p.time_from_start.nanosec, p.positions)
               for p in msg.points if len(p.positions) == len(names)]
        if pts:
            xy = np.array([[pos[ix], pos[iy]] for _, pos in pts], dtype=float)
            ok = np.all(np.isfinite(xy), axis=1)
            self.builder.add_reference([t for (t, _), k in zip(pts, ok) if k], xy[ok, 0], xy[ok, 1])

    def publish(self, t_ns: int, q: np.ndarray, wheel_angles) -> None:
        """Publish the markers of the plant at q (stamped t_ns, sim time)."""
        from builtin_interfaces.msg import Time

        self.pub.publish(self.builder.update(Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000), q,
                                             wheel_angles))
        self.published += 1

    def on_state(self, k: int, t_ns: int, q: np.ndarray, wheel_angles) -> None:
        """Lockstep: the state of step k was published; markers every ``every`` steps."""
        if k % self.every == 0:
            self.publish(t_ns, q, wheel_angles)

    def on_publish(self, stepper, t_ns: int) -> None:
        """Lockstep, as an observer of the sim's :class:`~wmm_sim.stepper.SimStepper`: its state of t_ns goes out."""
        self.on_state(stepper.k, t_ns, stepper.plant.q, stepper.plant.wheel_angles)

    def _on_timer(self) -> None:
        got = self._state()
        if got is not None:
            self.publish(*got)

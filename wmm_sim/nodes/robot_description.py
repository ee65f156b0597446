"""`robot_description` (std_msgs/String, transient local: as robot_state_publisher does): the sim's robot file
as URDF (wmm_control.model.urdf), published once at start-up; a late RViz / Foxglove / recorder gets it at once."""

from __future__ import annotations

from std_msgs.msg import String

from wmm_control import topics
from wmm_control.errors import WmmError
from wmm_control.nodes import qos

__all__ = ["publish_robot_description"]


def publish_robot_description(node, robot):
    """The publisher (kept by the node), after publishing ``robot``'s URDF once; None (a WARN) when the robot file
    has what URDF cannot say: the sim runs on without it."""
    try:
        text = robot.urdf()
    except WmmError as err:
        node.get_logger().warn(f"no robot_description: {err}")
        return None
    pub = node.create_publisher(String, topics.ROBOT_DESCRIPTION, qos.DESCRIPTION_QOS)
    pub.publish(String(data=text))
    return pub

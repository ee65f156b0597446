"""Bags: record the stack's streams (rosbag2, MCAP, sim time), read them back into the time series of
`wmm run`, analyse them into metrics.json and the paper's figures, and replay them onto DDS.

ROS-free modules (importable without rclpy): topics, writer, cdr, reader (with alignment and timeseries),
analysis, figures, summary.
The recorder node (wmm_control.bag.recorder_node) and :mod:`wmm_control.bag.player` use rclpy (and
:mod:`wmm_control.bag.flow`, the replay's flow control, once it makes a gate).
"""

from wmm_control.bag.errors import BagError

__all__ = ["BagError"]

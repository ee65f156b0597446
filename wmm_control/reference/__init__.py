"""Desired output trajectories y_d(t) with analytic first and second derivatives."""

from wmm_control.reference.trajectory import CircleTrajectory, make_trajectory

__all__ = ["CircleTrajectory", "make_trajectory"]

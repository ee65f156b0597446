"""Desired output trajectories y_d(t) with analytic first and second derivatives (contract: :class:`Trajectory`)."""

from wmm_control.reference.trajectory import CircleTrajectory, Trajectory, make_trajectory

__all__ = ["Trajectory", "CircleTrajectory", "make_trajectory"]

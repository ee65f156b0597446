"""Shared test setup.

DDS must never leave this machine, and parallel test runs must not see each other's topics.
rclpy reads ``ROS_AUTOMATIC_DISCOVERY_RANGE`` and ``ROS_DOMAIN_ID`` when a context is created, and
processes started by tests inherit this environment, so the defaults are set here, at import:
pytest imports this file before it imports any test module, hence before anything imports rclpy.
``setdefault`` keeps values that the caller (``make test``, ``.ci/run``, a developer) chose.
The domain id is derived from the pid so that two pytest runs on one machine use different domains;
it stays within 1..100, where the DDS ports are clear of Linux's ephemeral port range.
"""

import os

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))


import pytest  # noqa: E402 - after the environment above


@pytest.fixture
def context():
    """A private rclpy context for one test (initialised, shut down after it)."""
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)

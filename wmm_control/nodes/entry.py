"""Entry points of the node executables (console scripts and ``lib/wmm_control/<exe>`` alike).

Each installs the exit handlers (:mod:`wmm_control.nodes.exits`) first and imports its node module only
then, so that a SIGINT or SIGTERM during the seconds of imports (numpy, Pinocchio, MuJoCo, rclpy) also
ends the process with exit code 0 and no traceback (right after the imports).
"""

from __future__ import annotations

from wmm_control.nodes import exits

__all__ = ["sim_node", "controller_node", "reference_node", "recorder_node", "stack_node"]


def _run(module: str, node: str) -> int:
    exits.install()
    import importlib
    import sys

    from wmm_control.config_loader import preflight
    from wmm_control.errors import ConfigError

    try:
        try:  # the params files before the node module's heavy imports: a refusal comes at once (run_main repeats it)
            preflight(sys.argv)
        except ConfigError as err:
            print(f"{node}: error: {err}", file=sys.stderr)
            return 2
        node_module = importlib.import_module(module)
        return 0 if exits.requested() else node_module.main()
    finally:
        # CPython's finalization resets Python-level handlers to SIG_DFL (a signal in the last milliseconds
        # would kill the process: exit -2 / -15); it leaves SIG_IGN alone.
        exits.ignore()


def sim_node() -> int:
    """`ros2 run wmm_control sim_node`."""
    return _run("wmm_sim.nodes.sim_node", "wmm_sim")


def controller_node() -> int:
    """`ros2 run wmm_control controller_node`."""
    return _run("wmm_control.nodes.controller_node", "wmm_controller")


def reference_node() -> int:
    """`ros2 run wmm_control reference_node`."""
    return _run("wmm_control.nodes.reference_node", "wmm_reference")


def recorder_node() -> int:
    """`ros2 run wmm_control recorder_node`."""
    return _run("wmm_control.bag.recorder_node", "wmm_recorder")


def stack_node() -> int:
    """`ros2 run wmm_control stack_node`: sim, reference and controller composed in one process."""
    return _run("wmm_control.nodes.stack_node", "stack_node")

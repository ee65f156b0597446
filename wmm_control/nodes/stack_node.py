"""`stack_node`: the sim, the reference and the controller composed in one process (ROS 2 component composition).

``ros2 run wmm_control stack_node --ros-args --params-file FILE`` takes the same params file as the three node
executables (each node reads its own section). The nodes still talk over DDS topics — the recorder, ``ros2
topic``, replay and the analysis see the same streams — but within one process Fast DDS delivers a sample to
a reader of the same participant as the writer publishes it, so the hops cost no wake-up:

- **lockstep**: one thread, one :class:`~wmm_control.nodes.spin.HotLoop` over the sim's command subscriptions
  and the controller's state subscriptions: the sim's step, its state, the controller's tick and its command
  follow each other back to back;
- **realtime**: until the sim starts stepping (the controller's answer to the state of t = 0), as lockstep;
  from then on the sim's stepping thread serves the controller's state subscriptions itself right after it
  publishes each state (:attr:`SimNode.composed_subscriptions`): state, law tick, command and the plant's step
  ahead on it in one thread, every period, with no thread or process hand-over on the critical path. The main thread serves everything else
  (the reference windows, parameters, services, diagnostics).

At the end the process lives on until the controller has answered the sim's end-of-run announcement with its own
totals (bounded: :data:`END_ANSWER_S`), so that a recorder accounts for the controller's streams exactly.

The controller's parameter changes, /reference windows and diagnostics are then handled on the main thread
while the stepping thread ticks: a window or a parameter set is handed over as one reference assignment
(applied at the next tick), as with a separate process.
"""

from __future__ import annotations

import sys
import time

from wmm_control.errors import ConfigError
from wmm_control.nodes import exits
from wmm_control.nodes.spin import SPIN_SLICE_S, HotLoop, run_main

__all__ = ["main", "build_stack", "NODE_NAMES"]

NODE_NAMES = ("wmm_sim", "wmm_reference", "wmm_controller")
END_ANSWER_S = 3.0  # [s, wall] after the sim's end, the longest wait for the controller's totals to be acknowledged


def build_stack(context=None):
    """(sim, reference, controller) nodes in ``context`` (parameters from the context's arguments). The robot file
    is loaded once: each node is handed the one the node before it loaded, and uses it when its
    ``model.description`` names the same file."""
    from wmm_control.nodes.controller_node import ControllerNode
    from wmm_control.nodes.reference_node import ReferenceNode
    from wmm_sim.nodes.sim_node import SimNode

    nodes = []
    robot = None
    try:
        for node_class in (ReferenceNode, ControllerNode, SimNode):
            nodes.append(node_class(context=context, robot=robot))
            robot = nodes[-1].robot
    except BaseException:
        for node in nodes:
            node.destroy_node()
        raise
    reference, controller, sim = nodes
    if sim.mode != controller.mode:
        for node in nodes:
            node.destroy_node()
        raise ConfigError(f"stack_node: wmm_sim mode {sim.mode!r} and wmm_controller mode {controller.mode!r} differ")
    if sim.dt_ns != controller.loop.period_ns:
        for node in nodes:
            node.destroy_node()
        raise ConfigError(f"stack_node: wmm_sim dt = {sim.dt_ns * 1e-9:g} s is not the control period 1/rate_hz = "
                          f"{controller.loop.period_ns * 1e-9:g} s of wmm_controller (set both: e.g. dt 0.002 and "
                          "rate_hz 500)")
    return sim, reference, controller


def _spin(executor, nodes) -> int:
    """Serve the stack until the sim finishes, a stop request or a shutdown, then until the controller announced its
    totals (module docstring); the sim's exit code."""
    controller, _, sim = nodes
    code = _spin_run(executor, controller, sim)
    if sim.finished.done() and not exits.requested():
        deadline = time.monotonic() + END_ANSWER_S
        while sim.context.ok() and not controller.announced and time.monotonic() < deadline and not exits.requested():
            executor.spin_once(timeout_sec=0.05)
        controller.acknowledged(max(deadline - time.monotonic(), 0.0))
    return code


def _spin_run(executor, controller, sim) -> int:
    ctrl_subs = list(controller.hot_subscriptions)
    if sim.mode == "lockstep":
        loop = HotLoop(executor, [*sim.hot_subscriptions, *ctrl_subs])
        while sim.context.ok() and not sim.finished.done() and not exits.requested():
            loop.spin_until(sim.finished, timeout_s=SPIN_SLICE_S)
        return int(sim.exit_code)
    loop = HotLoop(executor, ctrl_subs)  # realtime, before the start: the answer to t = 0 on this thread
    while sim.context.ok() and not sim.realtime_started.done() and not sim.finished.done() and not exits.requested():
        loop.spin_until(sim.realtime_started, timeout_s=SPIN_SLICE_S)
    for sub in ctrl_subs:  # from now on the stepping thread takes the controller's state
        sub.callback_group.claimed = True
    sim.composed_subscriptions = ctrl_subs
    while sim.context.ok() and not sim.finished.done() and not exits.requested():
        executor.spin_until_future_complete(sim.finished, timeout_sec=SPIN_SLICE_S)
    return int(sim.exit_code)


def main(args: list[str] | None = None, *, on_sim=None) -> int:
    """``ros2 run wmm_control stack_node --ros-args --params-file FILE``: exit code as the sim node's (0 after a
    normal end, SIGINT or SIGTERM; 1 on a plant error; 2 for a refused configuration, one line).
    Node-specific overrides take the node's name: ``-p wmm_sim:duration:=3.0``; ``on_sim(sim)`` is called with the
    sim node once built (the bench attaches its recording)."""

    def build():
        sim, reference, controller = build_stack()
        if on_sim is not None:  # (the bench: an observer of the sim's stepper)
            on_sim(sim)
        return controller, reference, sim  # destroyed in this order: the sim last (its end-of-run handshake)

    return run_main("stack_node", build, args, spin=_spin)


if __name__ == "__main__":
    sys.exit(main())

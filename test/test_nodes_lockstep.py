"""The three nodes in one executor, lockstep over DDS: the same run as the headless runner; pause/step/reset.

Each test builds its own rclpy context (InProcessStack) and closes it, so the tests are independent.
"""

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from std_srvs.srv import SetBool, Trigger

from wmm_control.nodes.inprocess import InProcessStack
from wmm_control.runner import build_experiment, run
from wmm_control.scenario import load_scenario

pytestmark = pytest.mark.timeout(120)

CONFIG = "config/paper_fig5_9.yaml"
DT = 0.001


def headless(overrides=(), duration=0.3):
    scn = load_scenario(CONFIG, list(overrides))
    return run(build_experiment(scn, duration=duration), progress=False)[0]


def call(stack, srv_type, name, request):
    """Call a service of the sim through the stack's probe node, spinning the stack's executor."""
    client = stack.probe.create_client(srv_type, name)
    assert stack.spin_until(client.service_is_ready, 10.0), f"{name} not available"
    future = client.call_async(request)
    assert stack.spin_until(future.done, 10.0), f"{name} did not answer"
    stack.probe.destroy_client(client)
    return future.result()


def test_lockstep_over_dds_reproduces_the_headless_run():
    """sim + reference + controller over DDS give the headless runner's trajectory to 1e-9, tick by tick.

    Catches any mismatch in the state messages (frames, η from the twist, φ), in the reference window
    (times, interpolation), in command ordering, or a dropped / duplicated lockstep step (the adaptive
    state would then drift from the runner's).
    """
    N = 300
    ts = headless()
    scn = load_scenario(CONFIG, [f"sim.duration={N * DT}"])
    with InProcessStack(scn) as stack:
        sim_reports = []  # every status of the sim (the last one, "finished", at the end of the run)
        stack.probe.create_subscription(DiagnosticArray, "/diagnostics", lambda m: sim_reports.extend(
            s for s in m.status if s.hardware_id == "wmm_sim"), 100)
        wall = stack.run()
        t, _ = stack.internals()
        assert stack.sim.k == N and stack.controller.ticks == N
        assert np.array_equal(np.round(t / DT).astype(int), np.arange(N))  # every state once, in order
        for sig, key in (("y", "y"), ("y_d", "y_d"), ("e", "e"), ("mu", "mu"), ("eps", "eps"), ("z", "z"),
                         ("tau", "tau"), ("tau_cmd", "tau_cmd")):
            got = stack.signal(sig)
            scale = max(1.0, float(np.max(np.abs(ts[key]))))
            assert np.max(np.abs(got - ts[key])) < 1e-9 * scale, sig
        assert np.max(np.abs(stack.signal("W_norm")[:, 0] - ts["W_norm"])) < 1e-9
        assert np.max(np.abs(stack.signal("alpha") - ts["alpha"])) < 1e-9
        assert np.all(stack.signal("ok") == 1.0)
        assert not stack.controller.rejected and not stack.sim.rejected
        assert "reference_wait" not in stack.controller.events  # the preview always led the controller
        print(f"in-process lockstep: {N / wall:.0f} steps/s")
        diags = {}
        stack.probe.create_subscription(DiagnosticArray, "/diagnostics",
                                        lambda m: diags.update({s.hardware_id: s for s in m.status}), 10)
        for node in (stack.controller, stack.reference):
            node.publish_diagnostics()
        assert stack.spin_until(lambda: {"wmm_controller", "wmm_reference"} <= set(diags), 5.0)
        reports = dict(diags)  # (later reports do not replace these)
        # the sim reports its final counts as it finishes (with the step statistics since its report before;
        # the reports after it have no steps to tell of)
        def at_end():
            return [r for r in sim_reports if {kv.key: kv.value for kv in r.values}.get("steps") == str(N)]

        assert stack.spin_until(lambda: at_end(), 5.0), [r.message for r in sim_reports]
        final = at_end()[0]
        ctl = {kv.key: kv.value for kv in reports["wmm_controller"].values}
        assert int(ctl["ticks"]) == N and 0 < int(ctl["tick_count"]) <= N  # tick_count: since the last report
        for loop in ("tick_compute", "tick_period"):
            mean, p99, top = (float(ctl[f"{loop}_{k}_us"]) for k in ("mean", "p99", "max"))
            assert 0 < mean <= top and 0 < p99 <= top, loop
        sim = {kv.key: kv.value for kv in final.values}
        assert int(sim["steps"]) == N and float(sim["step_compute_p99_us"]) > 0
        ref = {kv.key: kv.value for kv in reports["wmm_reference"].values}
        assert float(ref["window_end_s"]) > N * DT


@pytest.mark.parametrize("config,extra", [
    (CONFIG, ["controller.controller=passivity_arc"]),  # the law (71): 4 adaptive parameters
    ("config/type_2_1.yaml", []),  # a steering joint in /joint_states, γ¹ an output
    ("config/type_3_0.yaml", []),  # a lateral speed in the twist, φ an output
    ("config/type_1_1.yaml", []),  # η (steered wheel speed) ≠ the forward speed of P_o
])
def test_lockstep_other_laws_and_platforms(config, extra):
    """The same equivalence for the comparison law and for platforms whose state needs the steering joints
    and the full body twist (η recovered from [Q(γ); b(γ)ᵀ]), over 100 ticks."""
    N = 100
    scn = load_scenario(config, [f"sim.duration={N * DT}", *extra])
    ts = run(build_experiment(scn), progress=False)[0]
    with InProcessStack(scn) as stack:
        stack.run()
        assert stack.controller.ticks == N and not stack.controller.rejected
        for sig in ("y", "e", "tau"):
            scale = max(1.0, float(np.max(np.abs(ts[sig]))))
            assert np.max(np.abs(stack.signal(sig) - ts[sig])) < 1e-9 * scale, sig
        assert np.max(np.abs(stack.signal("alpha") - ts["alpha"])) < 1e-9


def test_pause_step_and_reset():
    """Pause holds the sim at one state; step advances exactly one control period; reset returns to q0 at
    t = 0 and the controller restarts its adaptive state: the run after the reset is the headless run."""
    ts = headless(duration=0.06)
    scn = load_scenario(CONFIG, ["sim.duration=10.0"])
    with InProcessStack(scn) as stack:
        sim = stack.sim
        assert stack.spin_until(lambda: sim.k >= 25)
        res = call(stack, SetBool, "/wmm_sim/pause", SetBool.Request(data=True))
        assert res.success and sim.paused
        stack.spin_until(lambda: False, 0.3)  # let anything in flight settle
        k = sim.k
        stack.spin_until(lambda: False, 0.3)
        assert sim.k == k, "the sim stepped while paused"
        res = call(stack, Trigger, "/wmm_sim/step", Trigger.Request())
        assert res.success, res.message
        stack.spin_until(lambda: False, 0.3)
        assert sim.k == k + 1, "step must advance exactly one control period"
        ticks_before = stack.controller.ticks
        res = call(stack, Trigger, "/wmm_sim/reset", Trigger.Request())
        assert res.success and sim.k == 0
        assert np.array_equal(sim.plant.q, np.asarray(scn.sim["q0"]))
        stack.spin_until(lambda: stack.controller.ticks > ticks_before, 5.0)  # the state at t = 0, answered
        res = call(stack, SetBool, "/wmm_sim/pause", SetBool.Request(data=False))
        assert res.success and not sim.paused
        assert stack.spin_until(lambda: sim.k >= 60)
        call(stack, SetBool, "/wmm_sim/pause", SetBool.Request(data=True))
        t, _ = stack.internals()
        restart = int(np.flatnonzero(np.diff(t) < 0)[-1]) + 1  # first row after the reset
        after = slice(restart, restart + 60)
        assert np.allclose(t[after], np.arange(60) * DT, atol=1e-12)
        assert np.max(np.abs(stack.signal("y")[after] - ts["y"])) < 1e-9
        assert np.max(np.abs(stack.signal("tau")[after] - ts["tau"])) < 1e-9
        assert stack.controller.events.get("controller_resets") == 1
        res = call(stack, Trigger, "/wmm_sim/step", Trigger.Request())
        assert res.success
        res = call(stack, SetBool, "/wmm_sim/pause", SetBool.Request(data=False))
        res = call(stack, Trigger, "/wmm_sim/step", Trigger.Request())
        assert not res.success and "not paused" in res.message

"""Lockstep recovers from a killed node and ignores a second sim (protocol v2), with the nodes as processes.

- The controller killed (SIGKILL) mid-run: the sim holds its state (sim time stands still), says so on
  /diagnostics (WARN within a second or two), offers the state again, and a newly started controller picks
  the run up: the run completes every step and the sim paired twice.
- The same for the reference node: the controller holds its window (it reaches a preview ahead), then waits
  for a window; the new reference node learns the current sim time from the transient-local /clock and
  publishes one; the run completes.
- A second sim_node started mid-run refuses to start (ERROR, exit 1, never publishes); every node reports the
  second /clock publisher; the first run completes and equals the headless run.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from stack_observer import Observer, start_node
from wmm_control.runner import build_experiment, run
from wmm_control.scenario import load_scenario

pytestmark = pytest.mark.timeout(240)

CONFIG = Path("config/paper_fig5_9.yaml").resolve()
DURATION = 6.0  # the last window of a killed reference node reaches ~1 s ahead (preview_s 0.5 here): the run must
# outlast it
SHORT = "preview_s:=0.5"  # the reference node's old 1 s window, so that killing it stalls the run (the default 10 s
# horizon outlasts the run: test_a_killed_reference_node_costs_nothing_within_the_horizon)


@pytest.fixture
def stack(tmp_path, private_domain):
    """start(name, *params, tag='') → NodeProcess; all stopped (SIGINT, then harder) at the end."""
    started = []

    def start(name: str, *params: str, tag: str = ""):
        node = start_node(name, CONFIG, tmp_path / "logs", *params, tag=tag)
        started.append(node)
        return node

    obs = Observer()
    yield start, obs
    for node in reversed(started):
        node.stop(grace_s=5.0)
    obs.close()


def _stands_still(obs: Observer, seconds: float) -> tuple[int, int]:
    before = obs.sim_ns
    obs.spin_for(seconds)
    return before, obs.sim_ns


@pytest.mark.parametrize("victim", ["controller_node", "reference_node"])
def test_lockstep_resumes_after_a_node_is_killed_and_restarted(stack, victim):
    start, obs = stack
    sim = start("sim_node", f"duration:={DURATION}")
    nodes = {"reference_node": start("reference_node", SHORT), "controller_node": start("controller_node")}
    assert obs.spin_until(lambda: obs.sim_ns >= 1_000_000_000, 60.0), "the run did not start"
    nodes[victim].proc.kill()
    nodes[victim].wait(5.0)
    # the controller holds a window that reaches a preview ahead: wait until sim time stands still
    assert obs.spin_until(lambda: _stands_still(obs, 0.5)[0] == obs.sim_ns, 10.0), "sim time never stopped"
    t_stop = obs.sim_ns
    warned = obs.spin_until(lambda: obs.levels.get("wmm_sim", 0) >= 1 and "waiting" in obs.messages.get("wmm_sim", "")
                            or obs.levels.get("wmm_controller", 0) >= 1 and "waiting" in
                            obs.messages.get("wmm_controller", ""), 4.0)
    assert warned, f"the stall was not reported: {obs.messages}"
    assert obs.sim_ns == t_stop and sim.alive()
    start(victim, *((SHORT,) if victim == "reference_node" else ()), tag="_2")
    assert obs.spin_until(lambda: not sim.alive(), 90.0), "the run did not resume"
    obs.spin_for(0.3)
    assert sim.returncode == 0, sim.tail()
    assert obs.sim_ns >= (DURATION - 0.001) * 1e9 - 1
    assert int(obs.values["wmm_sim"]["steps"]) == round(DURATION / 0.001)
    if victim == "controller_node":
        assert obs.values["wmm_sim"]["controller_pairings"] == "2", obs.values["wmm_sim"]
    print(f"\n{victim} killed at sim t = {t_stop * 1e-9:.3f} s; resumed; sim events: "
          f"{ {k: v for k, v in obs.values['wmm_sim'].items() if k.startswith(('events/', 'rejected/'))} }")


def test_a_killed_reference_node_costs_nothing_within_the_horizon(stack):
    """Lockstep with the default 10 s horizon: the reference node killed at 1 s of a 6 s run is never missed —
    the run goes to its end without a restart, the controller never waits for a window."""
    start, obs = stack
    sim = start("sim_node", f"duration:={DURATION}")
    ref = start("reference_node")
    start("controller_node")
    assert obs.spin_until(lambda: obs.sim_ns >= 1_000_000_000, 60.0), "the run did not start"
    ref.proc.kill()
    ref.wait(5.0)
    assert obs.spin_until(lambda: not sim.alive(), 90.0), "the run did not finish"
    obs.spin_for(0.3)
    assert sim.returncode == 0, sim.tail()
    assert int(obs.values["wmm_sim"]["steps"]) == round(DURATION / 0.001)
    ctl = obs.values["wmm_controller"]
    assert "events/reference_wait" not in ctl and ctl.get("waiting_for_reference") != "True", ctl


def test_a_second_sim_refuses_to_start_and_the_first_run_is_unchanged(tmp_path, private_domain):
    obs = Observer(clock=False)  # every internals row must be seen: no per-step /clock callback beside them
    others = [start_node(n, CONFIG, tmp_path / "logs") for n in ("reference_node", "controller_node")]
    first = second = None
    try:
        assert obs.spin_until(lambda: obs.internals.get_publisher_count() > 0, 60.0), "no controller"
        first = start_node("sim_node", CONFIG, tmp_path / "logs", "duration:=0.0")  # runs until stopped
        assert obs.spin_until(lambda: obs.sim_ns >= 500_000_000, 60.0), "the run did not start"
        second = start_node("sim_node", CONFIG, tmp_path / "logs", tag="_2")
        assert obs.spin_until(lambda: not second.alive(), 60.0) and second.returncode == 1, second.tail()
        assert "refusing to start" in second.log.read_text()
        for node in ("wmm_controller", "wmm_reference"):  # while the second sim was there, every node said so
            assert any(level == 2 and "/wmm_sim, /wmm_sim" in values.get("clock_error", "")
                       for level, _, values in obs.history.get(node, [])), (node, obs.messages)
        obs.spin_for(0.5)
        assert first.alive()
    finally:
        for node in [first, *others, second]:
            if node is not None:
                node.stop(grace_s=5.0)
        obs.spin_for(0.3)
        obs.close()
    assert first.returncode == 0, first.tail()
    t = np.array([r[0] for r in obs.rows])
    N = len(t)
    assert N > 1000 and np.array_equal(t, np.arange(N) * 1_000_000), "one law tick per step, in order"
    scn = load_scenario(str(CONFIG), [f"sim.duration={N * 0.001}"])
    ts = run(build_experiment(scn), progress=False)[0]  # the run's first N steps, headless
    vals = np.array([r[1] for r in obs.rows])
    names = obs.signal_names
    for sig in ("e", "tau"):
        got = vals[:, [i for i, n in enumerate(names) if n.startswith(sig + "/")]]
        assert np.max(np.abs(got - ts[sig])) < 1e-9 * max(1.0, float(np.max(np.abs(ts[sig])))), sig
    print(f"\nsecond sim refused; the first run's {N} steps equal the headless run")

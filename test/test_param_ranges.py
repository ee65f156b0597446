"""Ranges that mean what they say: every numeric parameter at and just beyond the edges of its declared range,
headless and as a live set through the parameter services — it runs, or it is refused with a reason; never a
crash. A value outside the declared range (an open lower bound included: limits.torque = 0) is always refused."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from std_srvs.srv import SetBool

from wmm_control.errors import WmmError
from wmm_control.model.description import load_description
from wmm_control.nodes.inprocess import InProcessStack
from wmm_control.params import FLOAT, FLOATS, INT, SCHEMAS
from wmm_control.runner import build_experiment, run
from wmm_control.scenario import load_scenario

pytestmark = pytest.mark.timeout(300)

CONFIG = "config/paper_fig5_9.yaml"
ALIAS = {"wmm_controller": "controller", "wmm_sim": "sim", "wmm_reference": "reference"}
BASE = load_scenario(CONFIG)


def edges(spec) -> list[tuple[float, bool]]:
    """(value, inside the declared range) at and just beyond each edge; 1e300 for an unbounded top."""
    out = []
    step = (lambda x: 1) if spec.type == INT else (lambda x: 1e-9 * max(1.0, abs(x)))
    if spec.lo is not None:
        out += [(spec.lo, not spec.lo_open), (spec.lo - step(spec.lo), False), (spec.lo + step(spec.lo), True)]
    if spec.hi is not None and math.isfinite(spec.hi):
        out += [(spec.hi, True), (spec.hi + step(spec.hi), False)]
    else:
        out += [(1e300, True)]
    return out


def numeric_cases(live_only: bool = False):
    for node, specs in SCHEMAS.items():
        for name, spec in sorted(specs.items()):
            if spec.type in (FLOAT, INT, FLOATS) and (spec.live or not live_only):
                for value, inside in edges(spec):
                    yield node, name, spec, value, inside


def as_value(spec, value, current):
    if spec.type == INT:
        return int(min(max(value, -(2**62)), 2**62))
    if spec.type == FLOATS:
        return [float(value)] * (len(current) if current else 4)
    return float(value)


def test_every_edge_headless_runs_or_is_refused():
    """20 steps of the paper scenario per edge value: a run (finite metrics, or a plant error) or a WmmError
    (one line); outside the declared range it is always refused, by the range check."""
    ran = refused = 0
    warnings.simplefilter("ignore", RuntimeWarning)
    for node, name, spec, value, inside in numeric_cases():
        if name == "duration":
            continue
        val = as_value(spec, value, BASE.params[node][name])
        item = f"{ALIAS[node]}.{name}={val!r}".replace(" ", "")
        try:
            scn = load_scenario(CONFIG, [item, "sim.duration=0.02"])
            _, metrics = run(build_experiment(scn), progress=False)
            ran += 1
        except WmmError as err:
            refused += 1
            assert "\n" not in str(err)
            if not inside:
                assert "expected a value in" in str(err), (item, str(err))
            continue
        assert inside, f"{item}: outside the declared range, yet it ran"
        assert isinstance(metrics["finite"], bool)
    assert ran > 50 and refused > 50


def test_torque_limit_is_positive_and_a_limit_above_the_rating_is_noted():
    """limits.torque = 0 (once a ZeroDivisionError in the law) is refused on both nodes; above the robot file's
    ctrlrange the description says which actuators are capped at their rating."""
    for node in ("controller", "sim"):
        with pytest.raises(WmmError, match=r"limits.torque: expected a value in \(0.0, inf\], got 0.0"):
            load_scenario(CONFIG, [f"{node}.limits.torque=0.0"])
    desc = load_description(BASE.sim["model.description"])
    assert desc.torque_rating_note(min(desc.ctrl_limit)) == ""
    note = desc.torque_rating_note(2 * max(desc.ctrl_limit))
    assert all(a in note for a in desc.actuators) and "capped" in note and "\n" not in note


def test_every_live_edge_is_applied_or_refused_and_the_run_goes_on():
    """Through the parameter services (what `ros2 param set` calls), every live numeric parameter of the three
    nodes at each edge: accepted, or refused with a reason; refused values leave the parameter as it was; the
    original is restored after an accepted one; then the run continues with finite efforts."""
    scn = load_scenario(CONFIG, ["sim.duration=10.0"])
    with InProcessStack(scn) as stack:
        assert stack.spin_until(lambda: stack.sim.k >= 20)
        pause = stack.probe.create_client(SetBool, "/wmm_sim/pause")
        assert stack.spin_until(pause.service_is_ready, 10.0)

        def paused(on: bool) -> None:
            fut = pause.call_async(SetBool.Request(data=on))
            assert stack.spin_until(fut.done, 10.0) and fut.result().success

        paused(True)
        clients = {}
        outcomes = {"accepted": 0, "refused": 0}
        for node, name, spec, value, inside in numeric_cases(live_only=True):
            client = clients.get(node)
            if client is None:
                client = clients[node] = AsyncParameterClient(stack.probe, node)
                assert client.wait_for_services(10.0)
            original = scn.params[node][name]
            val = as_value(spec, value, original)
            fut = client.set_parameters([Parameter(name, value=val)])
            assert stack.spin_until(fut.done, 10.0), f"{node}.{name}: no answer"
            res = fut.result().results[0]
            if res.successful:
                outcomes["accepted"] += 1
                assert inside, f"{node}.{name} = {val}: outside the declared range, yet accepted"
                if original != [] and original is not None:
                    fut = client.set_parameters([Parameter(name, value=original)])
                    assert stack.spin_until(fut.done, 10.0) and fut.result().results[0].successful
            else:
                outcomes["refused"] += 1
                assert res.reason, f"{node}.{name} = {val}: refused without a reason"
        paused(False)
        k = stack.sim.k
        assert stack.spin_until(lambda: stack.sim.k >= k + 200, 60.0), "the run did not go on"
        assert np.all(np.isfinite(stack.sim.plant.q))
    assert outcomes["accepted"] > 10 and outcomes["refused"] > 10, outcomes


def test_wmm_run_warns_in_one_line_about_a_limit_above_the_rating(tmp_path):
    """limits.torque above the robot file's ctrlrange: the run goes on (the plant caps it), with one warning line."""
    import subprocess
    import sys
    from pathlib import Path

    r = subprocess.run([str(Path(sys.executable).parent / "wmm"), "run", "--config", CONFIG, "--duration", "0.02",
                        "--set", "controller.limits.torque=50.0", "--out", str(tmp_path / "out")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    warnings_ = [line for line in r.stderr.splitlines() if "warning" in line]
    assert len(warnings_) == 1 and "exceeds the rating" in warnings_[0] and "capped" in warnings_[0]

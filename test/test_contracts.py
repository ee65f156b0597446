"""The typed contracts (wmm_sim.plants.Plant, wmm_control.control.Controller, wmm_control.reference.Trajectory):
every plant, law and trajectory shape the parameters can name has the Protocol's members (``isinstance``), its
methods take the Protocol's parameters (names, order, kinds: a renamed method or a changed arity fails here), and
one real call each answers with the documented shapes."""

from __future__ import annotations

import dataclasses
import inspect
import typing

import numpy as np
import pytest

from wmm_control.control import CONTROLLERS, Controller, ControllerState, Diagnostics, make_controller
from wmm_control.errors import ConfigError
from wmm_control.model import load_description
from wmm_control.params import SCHEMAS
from wmm_control.reference import Trajectory, make_trajectory
from wmm_control.runner import Experiment, build_experiment
from wmm_control.scenario import load_scenario
from wmm_sim.plants import PLANTS, Plant, PlantMetrics, make_plant
from wmm_sim.stepper import SimStepper

CONFIGS = ["paper_fig5_9.yaml", "type_1_1.yaml", "type_1_2.yaml", "type_2_0.yaml", "type_2_1.yaml", "type_3_0.yaml"]


def _members(proto: type) -> tuple[dict, set[str]]:
    """(methods by name, properties and data attributes) that the Protocol class itself declares."""
    methods = {n: f for n, f in vars(proto).items() if inspect.isfunction(f) and not n.startswith("_")}
    attrs = {n for n, f in vars(proto).items() if isinstance(f, property)} | set(vars(proto).get("__annotations__", {}))
    return methods, attrs


def check_contract(obj: object, proto: type) -> None:
    """AssertionError unless obj is an instance of proto with each method's parameters as proto writes them: the
    same names, order and kinds, any further parameter optional (a default)."""
    assert isinstance(obj, proto), f"{type(obj).__name__} lacks a member of {proto.__name__}"
    methods, attrs = _members(proto)
    for name in attrs:
        assert hasattr(obj, name), f"{type(obj).__name__}.{name}"
    for name, want_fn in methods.items():
        want = list(inspect.signature(want_fn).parameters.values())[1:]  # without self
        got = list(inspect.signature(getattr(obj, name)).parameters.values())  # bound: without self
        where = f"{type(obj).__name__}.{name}{inspect.signature(getattr(obj, name))}"
        assert [(p.name, p.kind) for p in got[:len(want)]] == [(p.name, p.kind) for p in want], \
            f"{where}: expected the parameters of {proto.__name__}.{name}{inspect.signature(want_fn)}"
        extra = [p for p in got[len(want):] if p.default is inspect.Parameter.empty
                 and p.kind not in (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD)]
        assert not extra, f"{where}: parameters the contract does not pass: {[p.name for p in extra]}"


def _fields(state) -> dict[str, np.ndarray]:
    return {f.name: np.array(getattr(state, f.name)) for f in dataclasses.fields(state)}


def _same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


# -- the checker itself ---------------------------------------------------------------------------------------
class _Renamed:
    """A trajectory whose sample is called something else."""

    p = 2

    def sample_at(self, t):
        return np.zeros(2), np.zeros(2), np.zeros(2)

    def sample_many(self, times):
        return np.zeros((len(times), 2)), np.zeros((len(times), 2)), np.zeros((len(times), 2))


class _Arity(_Renamed):
    """A trajectory whose sample needs one more argument."""

    def sample(self, t, window):
        return self.sample_at(t)


class _Reordered(_Renamed):
    """A trajectory whose sample_many takes its argument under another name."""

    def sample(self, t):
        return self.sample_at(t)

    def sample_many(self, t_s):
        return super().sample_many(t_s)


@pytest.mark.parametrize("bad", [_Renamed, _Arity, _Reordered])
def test_the_check_fails_on_a_renamed_method_or_a_changed_signature(bad):
    """check_contract can fail: a missing, renamed or re-signed method of the contract is an AssertionError."""
    with pytest.raises(AssertionError):
        check_contract(bad(), Trajectory)


def test_every_name_the_parameters_allow_has_an_implementation_under_test():
    """The factories' tables are the parameters' choices, so the tests below cover every plant and law."""
    assert tuple(SCHEMAS["wmm_sim"]["plant"].choices) == PLANTS
    assert tuple(SCHEMAS["wmm_controller"]["controller"].choices) == tuple(CONTROLLERS)


def test_factories_and_the_experiment_promise_the_contracts():
    """make_plant, make_controller, make_trajectory return, and an Experiment holds, the Protocol types."""
    from wmm_control.model.loaded import LoadedRobot  # (make_plant's `robot` is annotated under TYPE_CHECKING)

    assert typing.get_type_hints(make_plant, localns={"LoadedRobot": LoadedRobot})["return"] is Plant
    assert typing.get_type_hints(make_controller)["return"] is Controller
    assert typing.get_type_hints(make_trajectory)["return"] is Trajectory
    hints = typing.get_type_hints(Experiment)
    assert (hints["plant"], hints["controller"], hints["trajectory"]) == (Plant, Controller, Trajectory)


# -- plants ---------------------------------------------------------------------------------------------------
def _plant_cases():
    for config in CONFIGS:
        for kind in PLANTS:
            yield pytest.param(config, kind, id=f"{kind}-{config.removesuffix('.yaml')}")


@pytest.mark.parametrize("config,kind", list(_plant_cases()))
def test_plant_keeps_its_contract(config, kind):
    """reset → t = 0 at q0 at rest; step(τ) returns the (p,) torque applied (τ as given: the one clip is the
    sim's SimStepper, which saturates at ±tau_max), advances t by dt and gives fresh q (nq,), v (p,), wheel_angles
    (n_wheels,)."""
    sim = load_scenario(config, [f"sim.plant={kind}"]).sim
    desc = load_description(sim["model.description"])
    if kind == "mujoco" and not desc.mujoco:
        pytest.skip(f"{desc.path.name} is not marked as a MuJoCo model")
    plant = make_plant(sim)
    check_contract(plant, Plant)
    assert plant.name == kind
    p, nq, nw = plant.robot.p, desc.nq, len(desc.wheels)
    plant.reset()
    assert plant.t == 0.0 and plant.q.shape == (nq,) and plant.v.shape == (p,) and plant.wheel_angles.shape == (nw,)
    np.testing.assert_allclose(plant.q, sim["q0"], atol=1e-6)
    assert np.asarray(plant.tau_max).shape == (p,)
    q0 = plant.q
    tau = np.where(np.arange(p) % 2 == 0, 1e3, -1e3)  # beyond every limit, both signs
    stepper = SimStepper(plant, mode="lockstep", steps=None, outbox=None, actuators=list(desc.actuators),
                         order=np.arange(p))
    applied = stepper.step(tau)  # (the one clip, then plant.step)
    assert applied.shape == (p,)
    np.testing.assert_array_equal(applied, np.sign(tau) * plant.tau_max)
    assert stepper.k == 1 and stepper.tau_applied is applied
    assert plant.t == pytest.approx(plant.dt)
    assert plant.q.shape == (nq,) and plant.v.shape == (p,) and plant.wheel_angles.shape == (nw,)
    assert plant.q is not q0 and np.all(np.isfinite(plant.v)) and np.any(plant.v != 0.0)
    assert isinstance(plant, PlantMetrics) == hasattr(plant, "extra_metrics")
    if isinstance(plant, PlantMetrics):
        check_contract(plant, PlantMetrics)
        extra = plant.extra_metrics()
        assert extra and all(isinstance(k, str) and isinstance(v, float) for k, v in extra.items())


# -- controllers ----------------------------------------------------------------------------------------------
@pytest.fixture(scope="module", params=list(CONTROLLERS))
def experiment(request) -> Experiment:
    """The paper's scenario with each law."""
    return build_experiment(load_scenario("paper_fig5_9.yaml", [f"controller.controller={request.param}"]),
                            duration=0.01)


def test_controller_keeps_its_contract(experiment):
    """step from the plant's state and a reference sample: τ_a (p,) finite within ±tau_max and the step's
    Diagnostics ((p,) signals, n_alpha entries of α); the state advances, a copy does not, reset restores it."""
    ctrl, plant, traj = experiment.controller, experiment.plant, experiment.trajectory
    check_contract(ctrl, Controller)
    check_contract(ctrl.state, ControllerState)
    assert ctrl.name == experiment.scenario.controller["controller"] and isinstance(ctrl.n_alpha, int)
    p = ctrl.p
    ctrl.reset()
    initial = ctrl.state.copy()
    assert initial is not ctrl.state and _same(_fields(initial), _fields(ctrl.state))
    t = 0.2  # away from t = 0, where the reference and the plant agree closely
    tau, diag = ctrl.step(t, plant.q, plant.v, *traj.sample(t))
    assert isinstance(diag, Diagnostics) and diag.ok and diag.failure == ""
    assert tau.shape == (p,) and np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= ctrl.tau_max)
    for name in ("y", "e", "mu", "eps", "z", "tau_cmd", "violated"):
        assert np.shape(getattr(diag, name)) == (p,), name
    assert np.shape(diag.alpha) == (ctrl.n_alpha,)
    after = _fields(ctrl.state)
    assert not _same(after, _fields(initial)), "step did not advance the adaptive state"
    assert _same(_fields(initial), _fields(initial.copy()))
    ctrl.reset()
    assert _same(_fields(ctrl.state), _fields(initial))
    assert ctrl.dt == pytest.approx(1.0 / experiment.scenario.controller["rate_hz"])


def test_controller_configure_is_all_or_nothing(experiment):
    """A parameter set with one bad entry raises ConfigError and leaves every public attribute as it was, even
    those the set would have changed before the bad entry was reached."""
    ctrl = experiment.controller
    params = dict(ctrl.params)
    before = {k: v for k, v in vars(ctrl).items() if not k.startswith("_")}
    bad = {**params, "baseline.lambda0": [2.0] * ctrl.p, "gains.kp": [10.0] * ctrl.p, "ppf.mu0": [1.0]}
    with pytest.raises(ConfigError, match="ppf.mu0"):
        ctrl.configure(bad)
    assert all(getattr(ctrl, k) is v for k, v in before.items())
    ctrl.configure(params)  # a good set is taken
    assert ctrl.params == params


# -- trajectories ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("shape", SCHEMAS["wmm_reference"]["shape"].choices)
def test_trajectory_keeps_its_contract(shape):
    """sample(t) → (y_d, ẏ_d, ÿ_d), (p,) each and fresh, with ẏ_d, ÿ_d the derivatives (central differences);
    sample_many stacks sample over a window, (N, p) each."""
    scn = load_scenario("paper_fig5_9.yaml", [f"reference.shape={shape}"])
    desc = load_description(scn.controller["model.description"])
    traj = make_trajectory(scn.reference, desc.p - 2 - desc.n, desc.n)
    check_contract(traj, Trajectory)
    assert traj.p == desc.p
    t, h = 1.3, 1e-5
    y, yd, ydd = traj.sample(t)
    assert y.shape == yd.shape == ydd.shape == (traj.p,)
    y[:] = np.nan  # the caller's to keep
    assert np.all(np.isfinite(traj.sample(t)[0]))
    (y_m, yd_m, _), (y_p, yd_p, _) = traj.sample(t - h), traj.sample(t + h)
    np.testing.assert_allclose((y_p - y_m) / (2 * h), yd, atol=1e-6)
    np.testing.assert_allclose((yd_p - yd_m) / (2 * h), ydd, atol=1e-6)
    times = np.array([0.0, 0.5, t])
    stacked = traj.sample_many(times)
    assert len(stacked) == 3 and all(a.shape == (times.size, traj.p) for a in stacked)
    for k, tk in enumerate(times):
        for a, b in zip(stacked, traj.sample(float(tk))):
            np.testing.assert_array_equal(a[k], b)

"""wmm_control.campaign.space: --vary specifications, designs and their application (no simulation)."""

import pytest

from wmm_control.campaign.space import ALL_ELEMENTS, Assignment, apply_assignments, grid_design, parse_vary, \
    sample_design
from wmm_control.campaign.sweep_runs import run_seed
from wmm_control.errors import ConfigError
from wmm_control.scenario import load_scenario

BASE = load_scenario("config/default.yaml")


def test_specifications_name_the_schema_parameter_and_element():
    d = parse_vary("sim.payload.mass=0.0:2.0", BASE)
    assert (d.node, d.key, d.index, d.low, d.high, d.log) == ("wmm_sim", "payload.mass", None, 0.0, 2.0, False)
    assert d.label == "sim.payload.mass"
    d = parse_vary("wmm_controller.gains.kp[*]=10.0:200.0:log", BASE)
    assert (d.index, d.log, d.label) == (ALL_ELEMENTS, True, "controller.gains.kp[*]")
    d = parse_vary("sim.q0[0]=1.8:2.2", BASE)
    assert d.index == 0 and d.label == "sim.q0[0]"
    d = parse_vary("reference.omega=-0.2,0.2", BASE)
    assert d.choices == (-0.2, 0.2)
    d = parse_vary("controller.nn.hidden=4:12", BASE)
    assert d.integer and d.value(0.999) == 12 and isinstance(d.value(0.3), int)


@pytest.mark.parametrize("spec, words", [
    ("sim.payload.mas=0.0:1.0", "unknown parameter"),
    ("sim.payload.mass=1.0:0.0", "LOW < HIGH"),
    ("sim.payload.mass=0.0:1.0:log", "LOW > 0"),
    ("sim.payload.mass=-1.0:1.0", "payload.mass"),  # the schema's range refuses a negative mass
    ("sim.q0[9]=0.0:1.0", "no element 9"),
    ("sim.payload.mass[0]=0.0:1.0", "no element to vary"),
    ("reference.omega=1,2", "integer"),  # ROS typing: 1 is an integer, the parameter a double
    ("reference.omega=0.1,0.1", "twice"),
    ("controller.gains.kp=0.0:1.0", "a range needs a number"),
    ("controller.gains.kp[*]=0.0:nan", "finite"),
    ("sim.payload.mass", "expected node.param"),
    ("robot.x=0.0:1.0", "unknown node"),
])
def test_bad_specifications_are_refused_in_one_line(spec, words):
    with pytest.raises(ConfigError) as err:
        parse_vary(spec, BASE)
    assert words in str(err.value) and "\n" not in str(err.value)


def test_grid_is_every_combination_with_both_ends():
    a = parse_vary("sim.payload.mass=0.0:2.0", BASE)
    b = parse_vary("reference.omega=-0.2,0.2", BASE)
    pts = grid_design([a, b], 3)
    assert [(p[0].value, p[1].value) for p in pts] == [(0.0, -0.2), (0.0, 0.2), (1.0, -0.2), (1.0, 0.2),
                                                       (2.0, -0.2), (2.0, 0.2)]
    g = parse_vary("controller.nn.gamma_w=0.1:10.0:log", BASE).grid(3)
    assert g[0] == pytest.approx(0.1) and g[1] == pytest.approx(1.0) and g[2] == pytest.approx(10.0)


def test_latin_hypercube_is_stratified_and_reproducible():
    a = parse_vary("sim.payload.mass=0.0:2.0", BASE)
    b = parse_vary("reference.radius=1.5:3.0", BASE)
    p1, p2, p3 = (sample_design([a, b], 10, s) for s in (7, 7, 8))
    assert p1 == p2 and p1 != p3
    for j, d in enumerate((a, b)):  # one sample in each tenth of each range (Latin hypercube)
        strata = sorted(int(10 * (pt[j].value - d.low) / (d.high - d.low)) for pt in p1)
        assert strata == list(range(10))


def test_assignments_set_one_element_or_all_and_are_checked():
    scn = load_scenario("config/default.yaml")
    apply_assignments(scn, (Assignment("wmm_sim", "q0", 0, 2.1), Assignment("wmm_controller", "gains.kp",
                                                                            ALL_ELEMENTS, 70.0)))
    assert scn.sim["q0"][0] == 2.1 and scn.sim["q0"][1:] == BASE.sim["q0"][1:]
    assert scn.controller["gains.kp"] == [70.0] * 4
    with pytest.raises(ConfigError, match="limits.torque"):
        apply_assignments(scn, (Assignment("wmm_controller", "limits.torque", None, -1.0),))


def test_run_seeds_are_distinct_and_in_range():
    seeds = [run_seed(3, i) for i in range(200)]
    assert len(set(seeds)) == 200 and all(0 <= s < 2**31 for s in seeds)
    assert seeds == [run_seed(3, i) for i in range(200)] and seeds != [run_seed(4, i) for i in range(200)]

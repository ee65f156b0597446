"""Property-based tests of the scenario loader: whatever a file or --set holds, the loader either returns
values of the declared types inside their ranges, or raises ConfigError — never another exception."""

import math

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wmm_control.errors import ConfigError
from wmm_control.params import SCHEMAS
from wmm_control.scenario import load_scenario, nest

NODES = sorted(SCHEMAS)
KEYS = [(n, k) for n in NODES for k in sorted(SCHEMAS[n])]

scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.text(max_size=8),
                    st.floats(allow_nan=True, allow_infinity=True))
values = st.one_of(scalars, st.lists(scalars, max_size=6), st.dictionaries(st.text(max_size=4), scalars, max_size=2))


def check_types(scn):
    for node, params in scn.params.items():
        for key, val in params.items():
            spec = SCHEMAS[node][key]
            if spec.type == "double":
                assert isinstance(val, float) and math.isfinite(val)
                assert (spec.lo is None or val > spec.lo or (val == spec.lo and not spec.lo_open)) and (
                    spec.hi is None or val <= spec.hi)
            elif spec.type == "integer":
                assert isinstance(val, int) and not isinstance(val, bool)
            elif spec.type == "bool":
                assert isinstance(val, bool)
            elif spec.type == "string":
                assert isinstance(val, str) and (not spec.choices or val in spec.choices)
            elif spec.type == "double_array":
                assert all(isinstance(x, float) and math.isfinite(x) for x in val)
            else:
                assert all(isinstance(x, str) for x in val)


@given(key=st.sampled_from(KEYS), value=values)
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_any_value_in_a_file_is_typed_or_refused(tmp_path_factory, key, value):
    """One parameter set to an arbitrary YAML value: typed and in range, or a ConfigError naming it."""
    node, name = key
    path = tmp_path_factory.mktemp("s") / "s.yaml"
    path.write_text(yaml.safe_dump({node: {"ros__parameters": nest({name: value})}}))
    try:
        scn = load_scenario(path)
    except ConfigError as err:
        assert name.split(".")[0] in str(err) or "unknown parameter" in str(err) or "section" in str(err)
        return
    check_types(scn)


@given(text=st.text(max_size=200))
@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_arbitrary_text_is_a_scenario_or_a_config_error(tmp_path_factory, text):
    """Random bytes in a scenario file never escape as anything but ConfigError."""
    path = tmp_path_factory.mktemp("t") / "t.yaml"
    path.write_text(text)
    try:
        check_types(load_scenario(path))
    except ConfigError:
        pass


@given(key=st.sampled_from(KEYS), raw=st.text(max_size=20))
@settings(max_examples=300, deadline=None)
def test_any_set_override_is_typed_or_refused(key, raw):
    """--set node.param=<anything>: typed and in range, or ConfigError."""
    node, name = key
    try:
        scn = load_scenario(None, [f"{node}.{name}={raw}"])
    except ConfigError:
        return
    check_types(scn)

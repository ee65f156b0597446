"""The one params-file loader of `wmm run` and of every node's pre-flight (wmm_control.config_loader).

Whatever a file or a ``--set`` holds (random bytes, any nesting depth, any YAML document, any value of any
parameter), the loader answers with a scenario or with a ConfigError of one line, never another exception;
it types scalars exactly as rcl's params-file parser does (checked against rclpy); each of issue 14's holes is
refused in one line, exit 2, no traceback, by `wmm run --config` and by a node's ``--params-file`` alike.
"""

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wmm_control.config_loader import (MAX_DEPTH, MAX_ITEMS, params_files, preflight, read_params_file, read_text,
                                       ros_scalar)
from wmm_control.errors import ConfigError
from wmm_control.params import SCHEMAS
from wmm_control.scenario import CONFIG_DIR, load_scenario

BIN = Path(sys.executable).parent
KEYS = [(n, k) for n in sorted(SCHEMAS) for k in sorted(SCHEMAS[n])]
WORST = {"s": 0.0, "calls": 0, "process_s": 0.0, "processes": 0}  # slowest answers seen (loader; whole process)
HYPO = settings(deadline=None, max_examples=200, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                         HealthCheck.too_slow])


@pytest.fixture(scope="module", autouse=True)
def _report_worst_time(request):
    """After the module: the slowest answer seen (a measurement for the record, not an assertion)."""
    yield
    reporter = request.config.pluginmanager.get_plugin("terminalreporter")
    capture = request.config.pluginmanager.get_plugin("capturemanager")
    if reporter is not None and capture is not None and WORST["calls"]:
        with capture.global_and_fixture_disabled():
            reporter.write_line(f"\nconfig loader: slowest answer {WORST['s'] * 1e3:.1f} ms over {WORST['calls']} "
                                f"inputs; slowest refusing process {WORST['process_s']:.2f} s of {WORST['processes']}")


def answer(path=None, overrides=()):
    """load_scenario(path, overrides) → ('ok', scenario) or ('refused', message); any other exception escapes.
    A refusal must be one line; every answer must come within a generous 10 s (the target is < 1 s)."""
    t0 = time.perf_counter()
    try:
        out = ("ok", load_scenario(path, list(overrides)))
    except ConfigError as err:
        msg = str(err)
        assert msg and len(msg.splitlines()) == 1 and "\n" not in msg, repr(msg)
        out = ("refused", msg)
    elapsed = time.perf_counter() - t0
    WORST["s"], WORST["calls"] = max(WORST["s"], elapsed), WORST["calls"] + 1
    assert elapsed < 10.0
    return out


def write(tmp, data, name="s.yaml") -> Path:
    p = Path(tmp) / name
    p.write_bytes(data if isinstance(data, bytes) else data.encode())
    return p


def section(node: str, body: str) -> str:
    """A params file with one section; ``body`` indented under ros__parameters."""
    return f"{node}:\n  ros__parameters:\n" + "".join(f"    {line}\n" for line in body.splitlines())


# -- the holes of issue 14, and what else the loader refuses ----------------------------------------------------
def alias_bomb() -> str:
    """'billion laughs' in 342 bytes: 9^9 strings once expanded."""
    rows = ['a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    rows += [f"{c}: &{c} [{', '.join([f'*{p}'] * 9)}]" for p, c in zip("abcdefgh", "bcdefghi")]
    return "\n".join(rows) + "\n"


CASES = {  # name → (file content, what the one line says)
    "invalid_utf8": (b"wmm_sim:\n  ros__parameters:\n    plant: \xff\xfe\n", ":3: not UTF-8"),
    "nested_100000": ("[" * 100_000, ":1: malformed YAML"),
    "nested_mappings": ("wmm_sim:\n" + "".join("  " * (i + 1) + f"k{i}:\n" for i in range(MAX_DEPTH + 2)),
                        f"nested deeper than {MAX_DEPTH} levels"),
    "alias_bomb": (alias_bomb(), "anchors and aliases are not supported"),
    "q0_10001": (section("wmm_sim", "q0: [" + ", ".join(["0.0"] * (MAX_ITEMS + 1)) + "]"),
                 f"[wmm_sim]: q0: a list of more than {MAX_ITEMS} entries"),
    "q0_1000000": (section("wmm_sim", "q0: [" + ", ".join(["0.0"] * 1_000_000) + "]"),
                   "bytes, more than the 1000000 a params file may hold"),
    "duplicate_key": (section("wmm_sim", "dt: 0.001\ndt: 0.002"), ":4 [wmm_sim]: 'dt' twice in one mapping (lines 3"),
    "duplicate_section": (section("wmm_sim", "dt: 0.001") + section("wmm_sim", "plant: mujoco"),
                          ":4: section 'wmm_sim' twice (lines 1 and 4"),
    "same_node_twice": (section("wmm_sim", "dt: 0.001") + section("/**/wmm_sim", "plant: mujoco"),
                        "section '/**/wmm_sim' configures wmm_sim again (line 1"),
    "flattened_twice": (section("wmm_controller", "gains:\n  kp: [50.0, 50.0, 50.0, 50.0]\n"
                                                  "gains.kp: [60.0, 60.0, 60.0, 60.0]"),
                        ":5 [wmm_controller]: gains.kp: given twice (lines 4 and 5"),
    "integers_for_doubles": (section("wmm_controller", "gains:\n  kp: [50, 50, 50, 50]"),
                             ":4 [wmm_controller]: gains.kp: expected a double (write 50.0"),
    "mixed_list": (section("wmm_controller", "gains:\n  kp: [50.0, 50, 50.0, 50.0]"),
                   ":4 [wmm_controller]: gains.kp: a list mixes doubles and integers (ROS 2 refuses it): write 50.0"),
    "nested_list": (section("wmm_sim", "q0: [[2.0], 0.0]"), "a list inside a list"),
    "tag": (section("wmm_sim", "plant: !!str ideal"), "tags are not supported"),
    "no_value": (section("wmm_sim", "plant:"), ":3 [wmm_sim]: plant: no value"),
    "two_documents": (section("wmm_sim", "dt: 0.001") + "---\n" + section("wmm_sim", "dt: 0.002"),
                      ":4: a second YAML document"),
    "wildcard_section": (section("/**", "dt: 0.001"), "section '/**': name one node"),
    "alias_section": (section("sim", "dt: 0.001"), "unknown node 'sim'"),
    "empty": ("# nothing\n", "expected a mapping of node sections"),
}
SPECIAL = {"fifo": "not a regular file (a FIFO)", "directory": "not a regular file (a directory)",
           "dev_zero": "not a regular file (a character device)", "100MB": "100000000 bytes, more than the 1000000"}


def case_file(tmp_path: Path, name: str) -> Path:
    """The file of case ``name`` (CASES or SPECIAL) under tmp_path."""
    if name in CASES:
        return write(tmp_path, CASES[name][0], f"{name}.yaml")
    p = tmp_path / f"{name}.yaml"
    if name == "fifo":
        os.mkfifo(p)
    elif name == "directory":
        p.mkdir()
    elif name == "dev_zero":
        return Path("/dev/zero")
    else:
        with open(p, "wb") as f:
            f.truncate(100_000_000)  # sparse: no disk space used
    return p


ALL_CASES = {**{k: v[1] for k, v in CASES.items()}, **SPECIAL}


@pytest.mark.parametrize("name", sorted(ALL_CASES))
def test_each_hole_is_one_line_naming_file_and_line(tmp_path, name):
    """Each hole of issue 14 (and its neighbours) is a ConfigError of one line that names the file and says why."""
    path = case_file(tmp_path, name)
    kind, msg = answer(path)
    assert kind == "refused"
    assert msg.startswith(str(path)) and ALL_CASES[name] in msg, msg


def test_sections_naming_one_node_configure_it_alike(tmp_path):
    """wmm_sim, /wmm_sim and /**/wmm_sim each configure wmm_sim; the headless run takes their values."""
    for key in ("wmm_sim", "/wmm_sim", "/**/wmm_sim"):
        kind, scn = answer(write(tmp_path, section(key, "plant: mujoco\ndt: 0.002")))
        assert kind == "ok" and scn.sim["plant"] == "mujoco" and scn.sim["dt"] == 0.002, key


def test_values_are_typed_as_ros_types_them(tmp_path):
    """1e-3 is a double for ROS 2 (PyYAML's YAML 1.1 would read a string), 010 is 8, y is true, a quoted
    number is a string; rclpy's own parameters are allowed and ignored by the headless run."""
    pf = read_params_file(write(tmp_path, section("wmm_sim", "dt: 1e-3\nduration: 010\nplant: y\nmode: '5'\n"
                                                              "use_sim_time: true")))
    got = {k: p.value for k, p in pf.sections["wmm_sim"].items()}
    assert got == {"dt": 0.001, "duration": 8, "plant": True, "mode": "5", "use_sim_time": True}
    assert [type(v) for v in got.values()] == [float, int, bool, str, bool]
    kind, scn = answer(write(tmp_path, section("wmm_sim", "dt: 2e-3\nuse_sim_time: true")))
    assert kind == "ok" and scn.sim["dt"] == 0.002 and "use_sim_time" not in scn.sim


def test_set_and_file_follow_one_typing_rule(tmp_path):
    """`--set controller.gains.kp=[50,50,50,50]` is refused as the same line in a file is, with the fix to write;
    written 50.0 both take it."""
    kind, from_set = answer(None, ["controller.gains.kp=[50,50,50,50]"])
    assert kind == "refused" and "gains.kp: expected a double (write 50.0" in from_set
    kind, from_file = answer(write(tmp_path, section("wmm_controller", "gains:\n  kp: [50,50,50,50]")))
    assert kind == "refused" and "gains.kp: expected a double (write 50.0" in from_file
    kind, scn = answer(None, ["controller.gains.kp=[60.0,60.0,50.0,50.0]", "controller.limits.torque=1e2"])
    assert kind == "ok" and scn.controller["gains.kp"] == [60.0, 60.0, 50.0, 50.0]
    assert scn.controller["limits.torque"] == 100.0


def test_read_text_is_bounded(tmp_path):
    """A file one byte over the cap is refused; one at the cap is read."""
    p = write(tmp_path, b"#" * 1_000_001)
    with pytest.raises(ConfigError, match="more than the 1000000"):
        read_text(p)
    assert len(read_text(write(tmp_path, b"#" * 1_000_000, "ok.yaml"))) == 1_000_000


def test_params_files_are_found_among_the_ros_arguments():
    """Only --params-file FILE inside --ros-args … -- counts; an option's value is not taken for one."""
    argv = ["prog", "--params-file", "x", "--ros-args", "-p", "a:=--params-file", "--params-file", "f1",
            "-r", "--params-file", "--", "--params-file", "y", "--ros-args", "--params-file", "f2"]
    assert params_files(argv) == ["f1", "f2"]
    with pytest.raises(ConfigError, match="--params-file: expected a file"):
        params_files(["prog", "--ros-args", "--params-file"])


def test_every_shipped_config_and_a_demo_file_pass_every_preflight(tmp_path):
    """config/*.yaml, and a file with the recorder's section as `wmm demo` writes it, pass every node's
    pre-flight (the recorder checks its own section too) and load for `wmm run`."""
    from wmm_control.bag.recorder_node import NODE_NAME, RECORDER_PARAMS

    recorder = {NODE_NAME: {s.name: s for s in RECORDER_PARAMS}}
    doc = yaml.safe_load((CONFIG_DIR / "paper_fig5_9.yaml").read_text())
    doc[NODE_NAME] = {"ros__parameters": {"output": str(tmp_path / "bag"), "scenario": "demo", "min_free_mb": 50.0}}
    demo = write(tmp_path, yaml.safe_dump(doc, default_flow_style=None))
    for f in [*sorted(CONFIG_DIR.glob("*.yaml")), demo]:
        preflight(["node", "--ros-args", "--params-file", str(f)])
        preflight(["recorder_node", "--ros-args", "--params-file", str(f)], recorder)
        assert answer(f)[0] == "ok", f
    doc[NODE_NAME]["ros__parameters"]["min_free_mb"] = 50
    with pytest.raises(ConfigError, match=r"\[wmm_recorder\]: min_free_mb: expected a double \(write 50.0"):
        preflight(["recorder_node", "--ros-args", "--params-file", str(write(tmp_path, yaml.safe_dump(doc)))],
                  recorder)


# -- scalars: the loader's typing is rcl's (checked against rclpy's parser) -----------------------------------
TRICKY = ["50", "50.0", "1e6", "1e-3", "1.0e3", "y", "Y", "n", "yes", "No", "on", "OFF", "true", "null", "~", "010",
          "08", "0x10", "0X1F", "-0x10", "0x", "1_000", ".inf", "-.Inf", ".NaN", "inf", "-infinity", "nan", "nan(1)",
          "1e999", "-1e999", "1e-400", "4.9e-324", "99999999999999999999", "9223372036854775807",
          "9223372036854775808", "-9223372036854775808", "-9223372036854775809", "0x1p3", "0x1.8p1",
          "0xFFFFFFFFFFFFFFFFFF", "+5", "+.5", "5.", "1e", "e5", "0777777777777777777777777", "00", "-0", "+0x10",
          "1.5e+3", "abc", "0b101", "0o17", "3:25", "12e3x", "1" * 30]
scalar_text = st.text(alphabet="0123456789+-.eExXpPabcdfinINFAyYnNoOtTrRuUlsS_()", min_size=1, max_size=12)


def _plain(s: str) -> bool:
    """True when ``k: s`` holds s as one plain scalar (so that it tests the typing, not YAML syntax)."""
    try:
        events = list(yaml.parse(f"k: {s}\n", Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader)))
    except yaml.YAMLError:
        return False
    values = [e for e in events if isinstance(e, yaml.ScalarEvent)]
    return len(values) == 2 and values[1].value == s and values[1].style in ("", None) and values[1].tag is None


def _rcl_types(tmp_path: Path, scalars: list[str]) -> list:
    """The values rclpy's params-file parser gives ``p0: s0``, ``p1: s1``, … (a node declared from overrides)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    path = write(tmp_path, section("wmm_probe", "\n".join(f"p{i}: {s}" for i, s in enumerate(scalars))), "rcl.yaml")
    ctx = Context()
    rclpy.init(args=["--ros-args", "--params-file", str(path)], context=ctx)
    try:
        node = Node("wmm_probe", context=ctx, automatically_declare_parameters_from_overrides=True,
                    start_parameter_services=False, enable_rosout=False)
        out = [node.get_parameter(f"p{i}").value for i in range(len(scalars))]
        node.destroy_node()
        return out
    finally:
        rclpy.try_shutdown(context=ctx)


def _same(a, b) -> bool:
    return type(a) is type(b) and (a == b or (a != a and b != b))


@given(extra=st.lists(scalar_text, min_size=1, max_size=60))
@settings(deadline=None, max_examples=15, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_scalars_are_typed_exactly_as_rcl_types_them(tmp_path_factory, private_domain, extra):
    """bool, int (C strtol, base 0), double (C strtod, no ERANGE) or string, per value: as rclpy has it."""
    scalars = [s for s in dict.fromkeys([*TRICKY, *extra]) if _plain(s)]
    rcl = _rcl_types(tmp_path_factory.mktemp("rcl"), scalars)
    wrong = [(s, r, ros_scalar(s, False)) for s, r in zip(scalars, rcl) if not _same(r, ros_scalar(s, False))]
    assert not wrong


# -- properties: a scenario or one line, never anything else --------------------------------------------------
def check_types(scn):
    for node, values in scn.params.items():
        for key, val in values.items():
            spec = SCHEMAS[node][key]
            want = {"double": float, "integer": int, "bool": bool, "string": str}.get(spec.type, list)
            assert type(val) is want, (key, val)
            if spec.type == "double":
                assert (spec.lo is None or val >= spec.lo) and (spec.hi is None or val <= spec.hi)


@given(data=st.binary(max_size=4000))
@HYPO
def test_random_bytes_give_a_scenario_or_one_line(tmp_path_factory, data):
    """Any bytes in a scenario file: a typed scenario or a ConfigError of one line."""
    kind, out = answer(write(tmp_path_factory.mktemp("b"), data))
    if kind == "ok":
        check_types(out)


@given(depth=st.one_of(st.integers(1, 40), st.integers(1, 200_000)), opener=st.sampled_from(["[", "{a: ", "- "]),
       closed=st.booleans())
@HYPO
def test_any_nesting_depth_gives_a_scenario_or_one_line(tmp_path_factory, depth, opener, closed):
    """[[[…, {a: {a: …, block lists in lists, closed or not, any depth: one line; deeper than the cap, refused."""
    close = {"[": "]", "{a: ": "}", "- ": ""}[opener]
    if opener == "- ":  # one line per level, indented: quadratic in size, hence at most 600 levels
        text = "".join("  " * i + "-\n" for i in range(min(depth, 600)))
    else:
        text = opener * depth + (close * depth if closed else "")
    kind, out = answer(write(tmp_path_factory.mktemp("n"), text))
    assert kind == "refused"  # no nesting of these is a scenario; the point is how it is refused
    assert "Traceback" not in out


yaml_scalars = st.one_of(st.none(), st.booleans(), st.integers(-2**70, 2**70), st.floats(), st.text(max_size=10),
                         st.sampled_from(["1e-3", "y", "010", "0x1f", ".inf", "null", ""]))
yaml_trees = st.recursive(yaml_scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=5), st.dictionaries(st.one_of(st.text(max_size=8), st.sampled_from(
        ["wmm_sim", "/wmm_sim", "/**/wmm_sim", "wmm_controller", "wmm_reference", "ros__parameters", "gains", "kp",
         "dt", "q0", "plant"])), inner, max_size=5)), max_leaves=30)
fragments = st.lists(st.sampled_from(["[", "]", "{", "}", ": ", ":", "- ", ", ", "&a ", "*a ", "!!str ", "\n", "  ",
                                      "wmm_sim", "/**/wmm_sim", "ros__parameters", "dt", "0.001", "50", "'", '"', "#",
                                      "---\n", "<<: ", "? ", "|\n", "q0", "\t", "\xff", "%YAML 1.1\n"]), max_size=60)


@given(tree=yaml_trees, style=st.sampled_from([None, True, False]))
@HYPO
def test_random_yaml_documents_give_a_scenario_or_one_line(tmp_path_factory, tree, style):
    """Any YAML document (random mappings, lists and scalars, in block or flow style)."""
    kind, out = answer(write(tmp_path_factory.mktemp("y"), yaml.safe_dump(tree, default_flow_style=style)))
    if kind == "ok":
        check_types(out)


@given(parts=fragments)
@HYPO
def test_random_yaml_syntax_gives_a_scenario_or_one_line(tmp_path_factory, parts):
    """Fragments of YAML syntax in any order (anchors, aliases, tags, merge keys, documents, tabs, bad bytes)."""
    kind, out = answer(write(tmp_path_factory.mktemp("f"), "".join(parts)))
    if kind == "ok":
        check_types(out)


value_token = st.one_of(st.from_regex(r"[-+.0-9a-zA-Z_]{1,12}", fullmatch=True),
                        st.sampled_from(["50", "50.0", "1e-3", "y", "true", ".inf", "'x'", '"5"', "lockstep",
                                         "mujoco", "clip", "circle", "0.001", "2.0", "-1.0"]))
value_text = st.one_of(value_token, st.lists(value_token, max_size=6).map(lambda xs: f"[{', '.join(xs)}]"))


@given(key=st.sampled_from(KEYS), text=value_text)
@settings(deadline=None, max_examples=400, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_every_parameter_takes_a_value_alike_from_a_file_and_from_set(tmp_path_factory, key, text):
    """Any value of any parameter: typed and in range or one line, and a file line ``param: VALUE`` and
    ``--set node.param=VALUE`` give the same answer (one typing rule)."""
    node, name = key
    *parents, leaf = name.split(".")
    body = "".join(f"{'  ' * i}{p}:\n" for i, p in enumerate(parents)) + f"{'  ' * len(parents)}{leaf}: {text}"
    path = write(tmp_path_factory.mktemp("v"), section(node, body))
    in_file, from_set = answer(path), answer(None, [f"{node}.{name}={text}"])
    assert in_file[0] == from_set[0], (in_file, from_set)
    if in_file[0] == "ok":
        check_types(in_file[1])
        assert in_file[1].params[node][name] == from_set[1].params[node][name]
    else:
        assert name in in_file[1] or "unknown" in in_file[1] or "list" in in_file[1], in_file[1]


# -- the same holes through the command line: `wmm run` and the nodes ------------------------------------------
def run(argv, cwd=None) -> subprocess.CompletedProcess:
    """``argv`` to its end (its wall time recorded: start-up and imports included)."""
    t0 = time.perf_counter()
    r = subprocess.run([str(a) for a in argv], capture_output=True, text=True, cwd=cwd, timeout=120,
                       stdin=subprocess.DEVNULL)
    WORST["process_s"] = max(WORST["process_s"], time.perf_counter() - t0)
    WORST["processes"] += 1
    return r


def assert_one_line_exit_2(r: subprocess.CompletedProcess, prog: str, expect: str) -> None:
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert lines[0].startswith(f"{prog}: error: ") and expect in lines[0], lines[0]


@pytest.mark.parametrize("name", sorted(ALL_CASES))
def test_wmm_run_refuses_each_hole_in_one_line(tmp_path, name):
    """`wmm run --config FILE`: exit 2, one line naming the file, no traceback, nothing written."""
    path = case_file(tmp_path, name)
    r = run([BIN / "wmm", "run", "--config", path, "--duration", "0.01", "--out", tmp_path / "out"])
    assert_one_line_exit_2(r, "wmm run", ALL_CASES[name])
    assert str(path) in r.stderr and not (tmp_path / "out").exists()


NODE_CASES = sorted(ALL_CASES)


@pytest.mark.parametrize("name", NODE_CASES)
def test_sim_node_refuses_each_hole_before_rclpy_parses_it(tmp_path, private_domain, name):
    """`sim_node --ros-args --params-file FILE`: the same line as `wmm run`'s, exit 2, no traceback."""
    path = case_file(tmp_path, name)
    r = run([BIN / "sim_node", "--ros-args", "--params-file", path])
    assert_one_line_exit_2(r, "wmm_sim", ALL_CASES[name])


@pytest.mark.parametrize("exe,prog", [("controller_node", "wmm_controller"), ("reference_node", "wmm_reference"),
                                      ("recorder_node", "wmm_recorder")])
def test_every_node_runs_the_preflight(tmp_path, private_domain, exe, prog):
    """The other three nodes refuse a file with a duplicated section, and one with integers for doubles, alike."""
    for name in ("same_node_twice", "integers_for_doubles"):
        r = run([BIN / exe, "--ros-args", "--params-file", case_file(tmp_path, name)])
        assert_one_line_exit_2(r, prog, ALL_CASES[name])


def test_recorder_refuses_dev_zero_as_scenario_file(tmp_path, private_domain):
    """`recorder_node -p scenario_file:=/dev/zero`: one line, exit 2, at once (nothing read), no bag left."""
    r = run([BIN / "recorder_node", "--ros-args", "-p", "scenario_file:=/dev/zero", "-p",
             f"output:={tmp_path / 'bag'}"])
    assert_one_line_exit_2(r, "wmm_recorder", "scenario_file: /dev/zero: not a regular file (a character device)")
    assert not (tmp_path / "bag").exists()


def test_a_node_without_a_params_file_problem_is_not_stopped_by_the_preflight(tmp_path, private_domain):
    """A good file passes the pre-flight: what stops the node then is its own check (an unknown -p name)."""
    r = run([BIN / "sim_node", "--ros-args", "--params-file", CONFIG_DIR / "paper_fig5_9.yaml", "-p",
             "duratoin:=3.0"])
    assert_one_line_exit_2(r, "wmm_sim", "duratoin (did you mean duration?)")


def test_names_in_messages_are_escaped_and_cut(tmp_path):
    """A key holding a newline is shown escaped, a key of 1,000 characters cut: the refusal stays one short line."""
    for key, shown in (('"a\\nb"', "'a\\nb'"), ("k" * 1000, "'" + "k" * 60 + "…'")):
        kind, msg = answer(write(tmp_path, section("wmm_sim", f"{key}: 1.0")))
        assert kind == "refused" and f"unknown parameter {shown} for wmm_sim" in msg and len(msg) < 400, msg

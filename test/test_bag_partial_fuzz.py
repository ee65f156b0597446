"""`wmm analyze` on partial bags never crashes (issue "Realtime on a loaded computer", item 2): a property test over
bags derived from one real realtime recording (test/partial_bags.py, recorded once per session): messages lost
per topic, over a window of the run or in one burst (counted by the recorder in wmm.lost, or not: lost before
DDS delivered them, or unseen); whole topics missing; the sim's end-of-run announcement and
the recorder's end-of-run custom_data missing; only the first messages; the MCAP cut off at a byte and repaired
by `wmm bag repair` (the recorder killed, or not). Deterministic: hypothesis derandomized, a bounded number of
examples (``WMM_FUZZ_EXAMPLES``, default 30), no example database; ``WMM_RECORDING=BAG`` derives them from that
bag instead of a fresh recording (conftest.py).

Per variant, what the README promises, the expected answer from the variant's stamps alone
(:func:`partial_bags.expected`): exit 0 for a complete run, 1 for an incomplete one (the summary says INCOMPLETE,
stderr says how far the sim got, metrics.json written) or one whose recorder counted losses (the summary and
stderr say how many messages the bag lacks), and exit 2 with one line and nothing written only for a
bag with nothing to analyse (no state of the run at or after its first law tick) or that is not readable. Never a
traceback. The metrics as assembled are JSON-native (Python str, int, float, bool, None, list, dict: no numpy
scalar) and finite, except the statistics of an empty selection (the steady part of a run shorter than four
rows), which are NaN as documented; a run whose wall time the bag does not record has wall_s and
realtime_factor null (not 0 and Infinity).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import tempfile
from pathlib import Path
from unittest import mock

import pytest
from hypothesis import HealthCheck, Phase, example, given, settings
from hypothesis import strategies as st
from partial_bags import END_OF_RUN_KEYS, LOOP_TOPICS, OTHER_KEYS, PARAMS_KEYS, Damage, describe, expected, write_variant

from wmm_control.bag import analysis
from wmm_control.cli import main as wmm

EXAMPLES = int(os.environ.get("WMM_FUZZ_EXAMPLES", "30"))  # (a deeper search by hand: WMM_FUZZ_EXAMPLES=500)
pytestmark = pytest.mark.timeout(600 + 10 * EXAMPLES)  # (a hang, not a loaded machine: 20× slower seen)
NATIVE = (str, int, float, bool, type(None))
EMPTY_SELECTION_NAN = ("rms_error_steady", "max_abs_error_steady")  # metrics.py: NaN over an empty steady part
SEEN: dict[str, list[str]] = {}  # answer → the damages that gave it (printed by the tally)

KINDS = ("gaps", "burst", "windows", "topics", "end of run", "first", "cut")
topic = st.sampled_from(LOOP_TOPICS)
fraction = st.floats(0.0, 1.0)
window = st.one_of(fraction.map(lambda f: (0.0, f)),  # the head lost (a subscription matched late)
                   fraction.map(lambda f: (f, 1.0)),  # the tail lost (a stream that stopped)
                   st.tuples(fraction, st.floats(0.0, 0.5)))  # a stretch in the middle


@st.composite
def damages(draw) -> Damage:
    """One to three kinds of damage at a time (all of them at once leaves nothing to analyse, mostly)."""
    kinds = draw(st.sets(st.sampled_from(KINDS), min_size=1, max_size=3))
    d = Damage(seed=draw(st.integers(0, 2**32 - 1)))
    d.counted = draw(st.booleans())  # (the recorder saw the gaps, bursts and windows: wmm.lost counts them)
    if "gaps" in kinds:  # realtime on a loaded machine: messages lost here and there
        d.gaps = draw(st.dictionaries(topic, st.floats(0.0, 0.95), min_size=1, max_size=8))
    if "burst" in kinds:  # a stall: every stream lost for a while
        d.burst = draw(st.tuples(fraction, st.floats(0.0, 0.5)))
    if "windows" in kinds:
        d.windows = draw(st.dictionaries(topic, window, min_size=1, max_size=3))
    if "topics" in kinds:
        d.drop_topics = draw(st.frozensets(topic, min_size=1, max_size=2))
    if "end of run" in kinds:  # the sim's announcement and the recorder's last custom_data
        d.drop_end_status = draw(st.booleans())
        keys = draw(st.frozensets(st.sampled_from(END_OF_RUN_KEYS + OTHER_KEYS), max_size=6))
        d.drop_keys = keys | ({draw(st.sampled_from(PARAMS_KEYS))} if draw(st.booleans()) else set())
    if "first" in kinds:  # (from 2 %: less is the empty bag, which the explicit examples have)
        d.keep_first = draw(st.floats(0.02, 1.0))
    if "cut" in kinds:
        d.truncate_at, d.killed = draw(st.floats(0.02, 1.0)), draw(st.booleans())
    return d


# crashes the fuzz found (each fixed at its cause; see the test of each below)
TICKS_AFTER_STATES = Damage(windows={"/joint_states": (0.2, 1.0), "/wmm_controller/internals": (0.0, 0.4)})


def analyze_cli(bag: Path, out: Path) -> tuple[int, str, str, list[dict]]:
    """`wmm analyze BAG --out OUT --no-figures` in this process: (exit code, stdout, stderr, the metrics dicts
    as analysis.load_run assembled them)."""
    assembled = []
    real = analysis.load_run

    def spy(*args, **kwargs):
        run = real(*args, **kwargs)
        assembled.append(run.metrics)
        return run

    so, se = io.StringIO(), io.StringIO()
    with mock.patch.object(analysis, "load_run", spy), contextlib.redirect_stdout(so), \
            contextlib.redirect_stderr(se):
        code = wmm(["analyze", str(bag), "--out", str(out), "--no-figures"])
    return code, so.getvalue(), se.getvalue(), assembled


def assert_json_native(x, where: str = "metrics") -> None:
    """Only Python's JSON types, all the way down (dicts with str keys, lists; no tuple, no numpy scalar), and
    finite floats but in the statistics of an empty selection."""
    if type(x) is dict:
        for k, v in x.items():
            assert type(k) is str, f"{where}: key {k!r}"
            assert_json_native(v, f"{where}.{k}")
    elif type(x) is list:
        for i, v in enumerate(x):
            assert_json_native(v, f"{where}[{i}]")
    else:
        assert type(x) in NATIVE, f"{where} is a {type(x).__module__}.{type(x).__name__}, not JSON-native"
        if type(x) is float and not math.isfinite(x):
            assert where.split(".")[1].split("[")[0] in EMPTY_SELECTION_NAN and math.isnan(x), f"{where} = {x}"


def check(rec, d: Damage, root: Path) -> str:
    """Analyse one variant and check the answer (module docstring); what it was, for the tally."""
    v = write_variant(rec, d, root / "bag")
    what = describe(d)
    if v.repair is not None:
        code, out, err = v.repair
        assert "Traceback" not in out + err, f"{what}: `wmm bag repair`\n{err}"
        assert code in (0, 2) and (code == 0 or err.count("\n") == 1), f"{what}: repair exit {code}\n{out}{err}"
    exp = expected(v.bag, rec)
    an = root / "an"
    code, out, err, assembled = analyze_cli(v.bag, an)
    assert "Traceback" not in out + err, f"{what}\n{err}"
    if not (exp.readable and exp.analysable):
        assert code == 2, f"{what}: exit {code}, expected 2 ({exp})\n{out}{err}"
        assert err.startswith("wmm analyze: error: ") and err.count("\n") == 1, f"{what}\n{err}"
        assert not an.exists()
        return "unreadable (exit 2)" if not exp.readable else "nothing to analyse (exit 2)"
    covered = exp.law_coverage >= 0.9
    assert code == (0 if exp.complete and not exp.recorder_lost and covered else 1), \
        f"{what}: exit {code}, expected {exp}\n{out}{err}"
    assert len(assembled) == 1
    assert_json_native(assembled[0])
    m = json.loads((an / "metrics.json").read_text())
    assert m["complete"] is exp.complete and m["sim_time_s"] == pytest.approx(exp.sim_time_s), (what, exp, m)
    assert (m["recording_lost"], m["recording_complete"]) == (exp.recorder_lost, not exp.recorder_lost), (what, m)
    assert m["law_coverage"] == pytest.approx(exp.law_coverage, abs=1e-12), (what, exp, m["law_coverage"])
    assert m == json.loads(json.dumps(assembled[0])), what
    if code == 0:
        assert err == "", f"{what}\n{err}"
        return "complete (exit 0)"
    assert err.count("\n") == 1 and err.endswith(f"; metrics.json written ({an / 'metrics.json'})\n"), err
    if not exp.complete:
        assert "— INCOMPLETE" in out and f"sim time {m['sim_time_s']:.3f} s of 0.5 s" in out, f"{what}\n{out}"
        assert err.startswith(f"wmm analyze: incomplete run: the sim reached {m['sim_time_s']:.3f} s of the "
                              "scenario's 0.5 s"), err
    if exp.recorder_lost:  # (the recording lost messages: every variant of it says so)
        assert f"recording: INCOMPLETE, {exp.recorder_lost} messages of the run not recorded" in out, out
        assert f"bag INCOMPLETE: {exp.recorder_lost} messages of the run not recorded" in err, err
    if not covered:
        assert f"law coverage {m['law_coverage']:.3f} below 0.9" in err, err
    return "incomplete (exit 1)" if not exp.complete else "losses counted (exit 1)"


@settings(max_examples=EXAMPLES, derandomize=True, database=None, deadline=None,
          phases=(Phase.explicit, Phase.generate, Phase.shrink),
          suppress_health_check=[HealthCheck.too_slow])
@given(damage=damages())
@example(damage=TICKS_AFTER_STATES)
@example(damage=Damage(truncate_at=0.6, killed=True))  # the recorder killed mid-run: repaired, incomplete
@example(damage=Damage(drop_end_status=True, drop_keys=frozenset(END_OF_RUN_KEYS), keep_first=0.5))
@example(damage=Damage(gaps={"/odom": 0.1}, windows={"/joint_states": (0.3, 0.1)}, counted=True))  # exit 1: lost
@example(damage=Damage(truncate_at=1e-5))  # cut inside the MCAP magic: no repair, the bag unreadable
def test_analyze_never_crashes_on_a_partial_bag(realtime_recording, damage):
    with tempfile.TemporaryDirectory() as tmp:
        SEEN.setdefault(check(realtime_recording, damage, Path(tmp)), []).append(describe(damage))


def test_tally_of_the_partial_bags():
    """(after the property test) every kind of answer was exercised: the fuzz is not all of one kind."""
    if not SEEN:
        pytest.skip("the property test did not run in this session")
    print("\npartial bags: " + ", ".join(f"{what} {len(d)}" for what, d in sorted(SEEN.items())))
    for what in ("unreadable (exit 2)", "nothing to analyse (exit 2)"):
        print("\n".join(f"  {what}: {d}" for d in SEEN.get(what, ())))
    assert {"complete (exit 0)", "incomplete (exit 1)", "losses counted (exit 1)", "nothing to analyse (exit 2)"} \
        <= set(SEEN), SEEN

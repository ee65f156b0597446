"""What a bag says about its recording (wmm_control.bag.recording): the loss line with the numbers the recorder
wrote, the realtime rate held, JSON-native metrics, and malformed custom_data taken as absent (never a crash)."""

from __future__ import annotations

import json

from hypothesis import given, settings
from hypothesis import strategies as st

from wmm_control.bag.recording import recording_report


def _custom(lost=None, published=None, end=None) -> dict:
    out = {}
    if lost is not None:
        out["wmm.lost"] = json.dumps(lost)
    if published is not None:
        out["wmm.published"] = json.dumps(published)
    if end is not None:
        out["wmm.end_of_run"] = json.dumps(end)
    return out


def test_a_complete_lockstep_bag_has_no_problem_and_no_rate():
    rep = recording_report(_custom({}, {"/clock": 1000}, {"mode": "lockstep", "steps_per_s": None}))
    assert rep.problem == "" and rep.line == ""
    assert rep.metrics == {"recording_lost": 0, "recording_complete": True}


def test_losses_are_one_line_with_the_numbers_of_metadata():
    """The hand-started recorder of the issue: 1,209 of 45,000 kept per stream."""
    lost = {"/joint_states": 43791, "/odom": 43791, "/rosout": 2}
    rep = recording_report(_custom(lost, {"/joint_states": 45000, "/odom": 45000}))
    assert rep.problem == ("bag INCOMPLETE: 87584 messages of the run not recorded: /joint_states 43791 of 45000, "
                           "/odom 43791 of 45000, /rosout 2")
    assert rep.metrics["recording_lost"] == 87584 and rep.metrics["recording_complete"] is False


def test_a_realtime_rate_below_99_percent_is_not_held():
    for rate, held in ((1000.0, True), (990.0, True), (989.0, False), (812.0, False)):
        rep = recording_report(_custom({}, {}, {"mode": "realtime", "steps_per_s": rate, "nominal_steps_per_s": 1000}))
        assert rep.metrics["realtime_held"] is held
        assert rep.line == f"realtime {'held' if held else 'not held'}: {rate:.0f} of 1000 steps/s"


JSONISH = st.recursive(st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats() | st.text(max_size=5),
                       lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=5), c, max_size=3),
                       max_leaves=8)


@settings(max_examples=200, derandomize=True, deadline=None)
@given(st.dictionaries(st.sampled_from(["wmm.lost", "wmm.published", "wmm.end_of_run"]),
                       st.one_of(JSONISH.map(lambda v: json.dumps(v, allow_nan=True)), st.text(max_size=8))))
def test_any_custom_data_gives_a_report_with_json_native_metrics(custom):
    rep = recording_report(custom)
    json.dumps(rep.metrics, allow_nan=False)  # JSON-native and finite
    assert isinstance(rep.problem, str) and "\n" not in rep.problem
    assert rep.metrics["recording_complete"] == (rep.metrics["recording_lost"] == 0)


def test_the_sims_own_command_counts_replace_the_bags_and_a_takeover_is_an_integrity_line():
    """A takeover run: the bag holds the rogue's commands and the displaced controller's; command_count is what
    the sim took, the refused ones by reason beside it; wmm.partner_changes ≥ 1 is the integrity line (exit 4)."""
    end = {"mode": "lockstep", "commands_accepted": 3000, "commands_refused": {"foreign_publisher": 1752}}
    custom = {**_custom({}, {"/clock": 3001}, end), "wmm.partner_changes": "1"}
    rep = recording_report(custom)
    assert rep.metrics["command_count"] == 3000
    assert rep.metrics["commands_refused"] == {"foreign_publisher": 1752}
    assert rep.metrics["partner_changes"] == 1 and "controller takeover" in rep.integrity
    assert rep.problem == ""  # (complete: the integrity line is its own)
    clean = recording_report({**_custom({}, {"/clock": 3001}, end), "wmm.partner_changes": "0"})
    assert clean.integrity == "" and clean.metrics["partner_changes"] == 0
    old = recording_report(_custom({}, {"/clock": 3001}, {"mode": "lockstep"}))  # a bag from before: neither
    assert "command_count" not in old.metrics and "partner_changes" not in old.metrics and old.integrity == ""
    bad = recording_report({**_custom({}, {}, end), "wmm.partner_changes": "many"})
    assert bad.metrics["partner_changes"] == -1 and "malformed" in bad.integrity  # never silently trusted

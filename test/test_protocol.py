"""The protocol's rules (wmm_control.protocol) on their own, and the stamped-command codec against rclpy's
serializer: stamps (the /clock reader: test_wire.py), partner pairing by sequence numbers, the lockstep answer
check."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from wmm_control.wire import JointCommandDecoder, JointCommandEncoder
from wmm_control.protocol import ECHO_WIDTH, Partner, PendingState, Reason, echo_of, log_due, stamp_ok

ACTUATORS = ["wheel_right", "wheel_left", "arm_joint1", "arm_joint2"]


def test_stamp_ok_edges():
    assert stamp_ok(0, 0) and stamp_ok(2**31 - 1, 999_999_999)
    assert not stamp_ok(-1, 0) and not stamp_ok(0, 1_000_000_000) and not stamp_ok(5, -1)


def test_log_due_doubles():
    assert [n for n in range(1, 70) if log_due(n)] == [1, 2, 4, 8, 16, 32, 64]
    assert not log_due(0)


def test_partner_pairs_with_the_first_writer_and_refuses_others():
    p = Partner(max_gap=1, timeout_s=1.0)
    assert p.admit(500, 0.0) and p.pairings == 1  # pairs with whoever comes first
    assert p.admit(501, 0.1) and p.admit(502, 0.2)
    assert not p.admit(1, 0.3)  # another writer, counting from 1
    assert not p.admit(502, 0.3) and not p.admit(504, 0.3)  # a repeat, a gap beyond max_gap
    assert p.admit(503, 0.4) and p.last == 503
    assert p.admit(None, 0.5) and p.last == 503  # no sequence number: admitted, no pairing


def test_partner_window_and_silence():
    p = Partner(max_gap=64, timeout_s=1.0)
    assert p.admit(500, 0.0)
    assert p.check(564, 0.1) and not p.check(565, 0.1) and not p.check(500, 0.1)
    assert p.check(3, 0.1) is False
    assert p.check(3, 1.2)  # the partner has been silent 1.2 s: a new one may pair
    p.accept(3, 1.2)
    assert p.last == 3 and p.pairings == 2
    assert not p.check(501, 1.3)  # the old writer is now the foreign one


def test_partner_check_does_not_move_the_partner_on():
    """A writer whose numbering sweeps through the window does not take the partner's place unless accepted."""
    p = Partner(max_gap=64, timeout_s=1.0)
    p.accept(100, 0.0)
    for seq in range(1, 10_000):  # a burst: each checked, refused for its content, never accepted
        p.check(seq, 0.001)
    assert p.last == 100 and p.check(101, 0.002)


def test_partner_rejects_a_bad_gap():
    with pytest.raises(ValueError):
        Partner(max_gap=0)


def test_pending_state_answers():
    pend = PendingState()
    assert not pend.waiting and pend.answer(0, 1) is Reason.COMMAND_NOT_PENDING
    pend.offer(5_000_000, 6, 0.0)
    assert pend.waiting and pend.answer(5_000_000, 6) is None
    assert pend.answer(4_000_000, 6) is Reason.COMMAND_NOT_PENDING  # the previous state's stamp
    assert pend.answer(5_000_000, 5) is Reason.COMMAND_BAD_ECHO  # the previous state's echo
    assert pend.answer(5_000_000, None) is Reason.COMMAND_BAD_ECHO
    pend.offer(5_000_000, 9, 0.5)  # re-offered: both offers' echoes answer it
    assert pend.offers == 2 and pend.since_s == 0.0 and pend.offered_s == 0.5
    assert pend.answer(5_000_000, 6) is None and pend.answer(5_000_000, 9) is None
    assert pend.answer(5_000_000, 10) is Reason.COMMAND_BAD_ECHO
    pend.clear()
    assert not pend.waiting and pend.answer(5_000_000, 6) is Reason.COMMAND_NOT_PENDING


def test_echo_of():
    assert echo_of("0" * 19 + "7") == 7 and echo_of("123") == 123
    assert echo_of("") is None and echo_of("12a") is None and echo_of("1" * (ECHO_WIDTH + 1)) is None
    assert echo_of("-5") is None and echo_of(" 5") is None


@given(st.integers(0, 2**31 - 1), st.integers(0, 999_999_999), st.integers(0, 10**ECHO_WIDTH - 1),
       st.lists(st.floats(-1e6, 1e6), min_size=4, max_size=4), st.permutations(range(4)))
@settings(max_examples=100, deadline=None)
def test_joint_command_round_trip_with_rclpy(sec, nanosec, echo, tau, perm):
    """Our encoder's bytes deserialize with rclpy to the stamped command; rclpy's serialization of any ordering
    of the names decodes to the same τ in robot file order."""
    order = np.array(perm)
    names = [ACTUATORS[i] for i in perm]
    tau = np.array(tau)
    t_ns = sec * 1_000_000_000 + nanosec
    buf = JointCommandEncoder(order, names).encode(t_ns, echo, tau)
    msg = deserialize_message(buf, JointState)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (sec, nanosec)
    assert msg.header.frame_id == f"{echo:0{ECHO_WIDTH}d}" and list(msg.name) == names
    assert list(msg.effort) == list(tau[order]) and not msg.position and not msg.velocity
    dec = JointCommandDecoder(ACTUATORS)
    assert dec.decode(serialize_message(msg)) is None
    assert dec.stamp_ns == t_ns and dec.echo == echo and np.array_equal(dec.tau, tau)


@pytest.mark.parametrize("msg,reason", [
    (JointState(name=ACTUATORS[:3], effort=[0.0] * 3), Reason.COMMAND_WRONG_LENGTH),
    (JointState(name=ACTUATORS[:3] + ["x"], effort=[0.0] * 4), Reason.COMMAND_WRONG_NAMES),
    (JointState(name=ACTUATORS, effort=[0.0, math.nan, 0.0, 0.0]), Reason.COMMAND_NONFINITE),
    (JointState(name=ACTUATORS, effort=[0.0] * 3), Reason.COMMAND_MALFORMED),
    (JointState(name=ACTUATORS), Reason.COMMAND_MALFORMED),
])
def test_joint_command_decoder_refuses(msg, reason):
    dec = JointCommandDecoder(ACTUATORS)
    assert dec.decode(serialize_message(msg)) is reason
    assert np.all(dec.tau == 0.0)  # nothing taken from a refused command


def test_joint_command_decoder_takes_huge_finite_efforts():
    """±1e308 are finite (the sim clips them to its limit): no overflow of a sum makes them 'non-finite'."""
    dec = JointCommandDecoder(ACTUATORS)
    assert dec.decode(serialize_message(JointState(name=ACTUATORS, effort=[0.0, 1e308, 1e308, -1e308]))) is None
    assert list(dec.tau) == [0.0, 1e308, 1e308, -1e308]


def test_pending_state_remembers_the_state_answered_last():
    pend = PendingState()
    pend.offer(1_000_000, 4, 0.0)
    pend.offer(1_000_000, 5, 0.5)  # re-offered
    pend.clear(answered=True)
    pend.offer(2_000_000, 6, 0.6)
    assert pend.answered_before(1_000_000, 5) and pend.answered_before(1_000_000, 4)
    assert not pend.answered_before(1_000_000, 6) and not pend.answered_before(2_000_000, 6)
    assert not pend.answered_before(1_000_000, None)
    pend.clear()  # abandoned (a reset): nothing is remembered
    assert not pend.answered_before(1_000_000, 5)


def test_joint_command_decoder_refuses_bad_stamps_and_bytes():
    dec = JointCommandDecoder(ACTUATORS)
    msg = JointState(name=ACTUATORS, effort=[1.0] * 4)
    msg.header.stamp.sec = -1
    assert dec.decode(serialize_message(msg)) is Reason.BAD_STAMP
    good = JointCommandEncoder(np.arange(4), ACTUATORS).encode(7, 3, np.ones(4))  # exact size, no padding
    assert dec.decode(good) is None
    for cut in range(len(good)):
        assert dec.decode(good[:cut]) is not None, cut
    assert dec.decode(b"\xff" * 64) is Reason.COMMAND_MALFORMED

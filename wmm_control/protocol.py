"""The stack's wire protocol (v2), ROS-free: why a message is refused, stamps, partners, lockstep answers.

Every node applies the same rules (docs/protocol.md is the contract in prose):

- **Stamps and clocks** (:func:`stamp_ok`; read on the wire by :func:`wmm_control.wire.clock.read_clock_ns`): a
  ``builtin_interfaces/Time`` is valid when ``sec >= 0`` and ``0 <= nanosec < 1e9``; a serialized
  ``rosgraph_msgs/Clock`` must be exactly one such stamp (12 bytes with the CDR header). Anything else is
  refused with a :class:`Reason`, never raised.
- **One partner per stream** (:class:`Partner`): rclpy 7.1.6's message info has no publisher GID, but every
  DDS writer numbers its samples 1, 2, 3, … on its own (``publication_sequence_number``). A node pairs with
  the writer of the first message it accepts on a stream and from then on accepts only messages that
  continue that writer's numbering (``last < seq <= last + max_gap``; ``max_gap`` 1 on a deep reliable
  reader, which sees every sample, larger on a depth-1 reader, which skips). A message that does not is
  ``foreign_publisher``. A partner silent for ``timeout_s`` of wall time is given up: the next message
  pairs anew (a restarted node, a paused run). Where the content can tell (the sim's commands), a message
  moves the partner on only once its content is accepted (:meth:`Partner.check`, :meth:`Partner.accept`),
  with a window of a few numbers: another writer whose numbering sweeps through the window (a burst) is
  refused for its content and never takes the partner's place.
- **Lockstep answers** (:class:`PendingState`): the sim publishes the state of t_k and steps only on the
  command that answers it: ``header.stamp`` = t_k, ``name`` = the actuators, and ``header.frame_id`` = the
  publication sequence number of a ``joint_states`` message of t_k (the echo), which the message's content
  does not carry: a writer that copies stamps and frame ids cannot forge it. A wrong, late or duplicate
  answer is refused and never consumed (and does not move the partner on); the sim re-offers the pending
  state (publishes it again) while it waits, so a restarted controller picks the run up. A second answer to a
  re-offered state (stamp and echo of the state answered last) is an event, ``late_answer``, not a refusal.
- **The limit**: a writer that reads the sequence numbers in the message info of the states and numbers its
  own commands into the partner's window can still pass for the partner: without DDS-Security (these
  wheels have none) nothing in-band proves who wrote a sample.
- **The end of a run** (:class:`EndOfRun`): before its writers go away, the sim publishes one status
  ``wmm_sim: end_of_run`` on /diagnostics: its mode, why it ended, the stamp of the last state and, per
  stream, how many samples its writer published (= the sequence number of its last sample). A recorder
  holds the whole run when each of its partners on those streams reached that number and, in lockstep, it
  holds the command and internals answering the last state; what is missing then is lost, counted.
  The controller answers the sim's announcement with its own, ``wmm_controller: end_of_run`` (the same
  fields; ``published`` for its command and internals streams, counted up to the announcement, after which it
  publishes nothing more for that run). A recorder's loss on a stream is then exactly the announced total
  minus the partner's messages in the bag (:func:`lost_exactly`).
- **Losses per writer** (:class:`SeqTracks`): with several writers on a topic, a message's number continues
  one of their numberings; a gap is counted only where no writer's numbering continues.
- **Rate-limited logs** (:func:`log_due`): the 1st, 2nd, 4th, 8th, … occurrence of a reason is logged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

__all__ = ["Reason", "NS", "stamp_ok", "Partner", "PendingState", "log_due", "echo_of",
           "ECHO_WIDTH", "START_SETTLE_S", "END_ACK_TIMEOUT_S", "EndOfRun", "END_OF_RUN_STATUS",
           "CONTROLLER_END_STATUS", "END_STATUSES", "lost_exactly", "SeqTracks"]

NS = 1_000_000_000
START_SETTLE_S = 0.5  # [s, wall] a start condition (readers matched) must hold this long: DDS matching settles
END_ACK_TIMEOUT_S = 20.0  # [s, wall] at the end, how long a writer waits for its readers' acknowledgements (a recorder
# up to RECORDED_DEPTH behind catches up meanwhile: the writer's history is lost with its process)
ECHO_WIDTH = 20  # digits of the echo in a command's header.frame_id (a uint64 in decimal, zero-padded)


class Reason(str, Enum):
    """Why a node refused a message (the key ``rejected/<value>`` of its /diagnostics status)."""

    FOREIGN_PUBLISHER = "foreign_publisher"  # not the writer this node is paired with on the stream
    # /clock and stamps
    CLOCK_MALFORMED = "clock_malformed"
    CLOCK_BAD_STAMP = "clock_bad_stamp"
    BAD_STAMP = "bad_stamp"  # a header stamp with sec < 0 or nanosec >= 1e9
    # the state (controller)
    JOINT_STATES_MALFORMED = "joint_states_malformed"
    JOINT_STATES_MISSING_JOINT = "joint_states_missing_joint"
    JOINT_STATES_NONFINITE = "joint_states_nonfinite"
    ODOM_MALFORMED = "odom_malformed"
    ODOM_NONFINITE = "odom_nonfinite"
    ODOM_BAD_QUATERNION = "odom_bad_quaternion"
    STATE_STAMP_MISMATCH = "state_stamp_mismatch"  # /joint_states and /odom of different stamps
    STATE_STAMP_PAST = "state_stamp_past"
    # /reference (controller)
    REFERENCE_WRONG_NAMES = "reference_wrong_names"
    REFERENCE_EMPTY = "reference_empty"
    REFERENCE_MALFORMED = "reference_malformed"
    REFERENCE_NONFINITE = "reference_nonfinite"
    REFERENCE_NOT_COVERING = "reference_not_covering"  # a window that does not cover the current time
    # commands (sim)
    COMMAND_MALFORMED = "command_malformed"
    COMMAND_WRONG_LENGTH = "command_wrong_length"
    COMMAND_NONFINITE = "command_nonfinite"
    COMMAND_WRONG_NAMES = "command_wrong_names"
    COMMAND_NOT_PENDING = "command_not_pending"  # lockstep: answers no state the sim waits for
    COMMAND_BAD_ECHO = "command_bad_echo"  # lockstep: header.frame_id is not the echo of the pending state
    COMMAND_FUTURE = "command_future"  # realtime: stamped after the sim's current time
    COMMAND_ARRAY_IN_LOCKSTEP = "command_array_in_lockstep"  # Float64MultiArray: off the lockstep path
    # the law (controller)
    LAW_ERROR = "law_error"
    LAW_NONFINITE = "law_nonfinite"

    def __str__(self) -> str:  # f"{reason}" gives the key
        return self.value


def stamp_ok(sec: int, nanosec: int) -> bool:
    """A builtin_interfaces/Time that is a sim time: sec >= 0 and 0 <= nanosec < 1e9."""
    return sec >= 0 and 0 <= nanosec < NS


def log_due(count: int) -> bool:
    """Whether the ``count``-th occurrence of something is logged: 1st, 2nd, 4th, 8th, …"""
    return count > 0 and count & (count - 1) == 0


def echo_of(frame_id: str) -> int | None:
    """The sequence number echoed in a command's header.frame_id (decimal digits), or None."""
    if not frame_id or len(frame_id) > ECHO_WIDTH or not frame_id.isdigit():
        return None
    return int(frame_id)


class Partner:
    """The one writer a node accepts on one stream, told apart by its publication sequence numbers.

    Parameters
    ----------
    max_gap:
        The largest step between two accepted sequence numbers: 1 where the reader sees every sample
        (reliable, deep enough), more where it keeps only the newest (depth 1).
    timeout_s:
        A partner silent this long [s, wall] is given up: the next message pairs anew.
    """

    def __init__(self, *, max_gap: int = 1, timeout_s: float = 1.0) -> None:
        if max_gap < 1:
            raise ValueError(f"Partner: max_gap must be >= 1, got {max_gap}")
        self.max_gap = int(max_gap)
        self.timeout_s = float(timeout_s)
        self.last: int | None = None  # sequence number of the last accepted message
        self.last_s = 0.0  # when it was accepted [s, wall]
        self.pairings = 0  # how often a (new) partner was taken

    @property
    def paired(self) -> bool:
        """Whether a partner is known."""
        return self.last is not None

    def release(self) -> None:
        """Forget the partner: the next message pairs anew."""
        self.last = None

    def silent(self, now_s: float) -> bool:
        """Whether the partner has been silent for longer than ``timeout_s``."""
        return self.last is None or now_s - self.last_s > self.timeout_s

    def check(self, seq: int | None, now_s: float) -> bool:
        """Whether a message numbered ``seq`` may come from the partner (or may pair: first message, partner
        silent), without taking it; :meth:`accept` then moves the partner on. None is always possible."""
        if seq is None or self.last is None:
            return True
        return self.last < seq <= self.last + self.max_gap or self.silent(now_s)

    def accept(self, seq: int | None, now_s: float) -> None:
        """Take the message numbered ``seq`` as the partner's (after :meth:`check`)."""
        if seq is None:
            return
        if self.last is None or not self.last < seq <= self.last + self.max_gap:
            self.pairings += 1  # first message, or a new partner after a silence
        self.last, self.last_s = seq, now_s

    def admit(self, seq: int | None, now_s: float) -> bool:
        """:meth:`check` and, when it passes, :meth:`accept`: for streams where the sequence number alone
        decides. None (no sequence numbers, e.g. a handler called directly) is accepted without pairing."""
        if not self.check(seq, now_s):
            return False
        self.accept(seq, now_s)
        return True


class PendingState:
    """The lockstep sim's state in flight: its stamp, the sequence numbers it was offered with, its age.

    ``offer(stamp, seq, now)`` records a publication of the state (first or re-offer) and ``answer(stamp,
    echo)`` checks a command against it: None when it answers the pending state, else the Reason.
    """

    def __init__(self) -> None:
        self.stamp_ns: int | None = None
        self.first_seq = 0  # joint_states sequence numbers of the first and the latest offer
        self.last_seq = 0
        self.offered_s = 0.0  # [s, wall] the latest offer
        self.since_s = 0.0  # [s, wall] the first offer
        self.offers = 0
        self.previous: tuple[int, int, int] | None = None  # (stamp, first, last sequence number) answered last

    @property
    def waiting(self) -> bool:
        """Whether a state waits for its answer."""
        return self.stamp_ns is not None

    def offer(self, stamp_ns: int, seq: int, now_s: float) -> None:
        """The state of ``stamp_ns`` was published as joint_states message number ``seq``."""
        if self.stamp_ns != stamp_ns:
            self.stamp_ns, self.first_seq, self.since_s, self.offers = stamp_ns, seq, now_s, 0
        self.last_seq, self.offered_s = seq, now_s
        self.offers += 1

    def clear(self, *, answered: bool = False) -> None:
        """Answered (``answered``: remembered for :meth:`answered_before`), or abandoned (a reset, the end)."""
        self.previous = (self.stamp_ns, self.first_seq, self.last_seq) if answered and self.waiting else None
        self.stamp_ns = None

    def answer(self, stamp_ns: int, echo: int | None) -> Reason | None:
        """None when (stamp, echo) answers the pending state, else why not."""
        if self.stamp_ns is None or stamp_ns != self.stamp_ns:
            return Reason.COMMAND_NOT_PENDING
        if echo is None or not self.first_seq <= echo <= self.last_seq:
            return Reason.COMMAND_BAD_ECHO
        return None

    def answered_before(self, stamp_ns: int, echo: int | None) -> bool:
        """Whether (stamp, echo) answers the state answered last (a second answer to one of its re-offers)."""
        prev = self.previous
        return prev is not None and stamp_ns == prev[0] and echo is not None and prev[1] <= echo <= prev[2]


END_OF_RUN_STATUS = "wmm_sim: end_of_run"  # the DiagnosticStatus name of the sim's end-of-run announcement
CONTROLLER_END_STATUS = "wmm_controller: end_of_run"  # ... and of the controller's answer to it (its totals)
END_STATUSES = (END_OF_RUN_STATUS, CONTROLLER_END_STATUS)
_PUBLISHED = "published:"
_REFUSED = "refused/"  # EndOfRun: the sim's refused commands by reason, under this prefix


@dataclass
class EndOfRun:
    """The sim's end-of-run announcement (module docstring): what a complete record of the run holds."""

    mode: str
    reason: str  # "finished" | "plant_error" | "stopped"
    last_stamp_ns: int | None  # stamp of the last state published (None: none was)
    published: dict[str, int] = field(default_factory=dict)  # topic -> samples its writer published
    steps_per_s: float | None = None  # realtime: the steps per wall second the run held (the sim's)
    nominal_steps_per_s: float | None = None  # ... and 1/dt
    partner_changes: int = 0  # the sim's: takeovers found on its command streams (wmm_sim.takeover)
    commands_accepted: int | None = None  # the sim's: commands it took (None: not announced)
    commands_refused: dict[str, int] = field(default_factory=dict)  # the sim's: reason -> commands refused

    def values(self) -> list[tuple[str, str]]:
        """The status' key-value pairs."""
        last = "" if self.last_stamp_ns is None else str(self.last_stamp_ns)
        rates = [] if self.steps_per_s is None else [("steps_per_s", f"{self.steps_per_s:.1f}"),
                                                     ("nominal_steps_per_s", f"{self.nominal_steps_per_s:g}")]
        return [("mode", self.mode), ("reason", self.reason), ("last_stamp_ns", last), *rates,
                ("partner_changes", str(self.partner_changes)),
                *(() if self.commands_accepted is None else (("commands_accepted", str(self.commands_accepted)),)),
                *((f"{_REFUSED}{r}", str(n)) for r, n in sorted(self.commands_refused.items())),
                *((f"{_PUBLISHED}{t}", str(n)) for t, n in sorted(self.published.items()))]

    @classmethod
    def from_values(cls, values: dict[str, str]) -> "EndOfRun | None":
        """Parsed back from the key-value pairs; None when they are not an announcement."""
        try:
            last = values.get("last_stamp_ns", "")
            published = {k[len(_PUBLISHED):]: int(v) for k, v in values.items() if k.startswith(_PUBLISHED)}
            if any(n < 0 for n in published.values()):
                return None
            rate, nominal = values.get("steps_per_s"), values.get("nominal_steps_per_s")
            rates = (float(rate), float(nominal)) if rate and nominal else (None, None)
            if rates[0] is not None and not all(math.isfinite(x) and x >= 0 for x in rates):
                rates = (None, None)
            changes = int(values.get("partner_changes") or 0)
            accepted = values.get("commands_accepted")
            refused = {k[len(_REFUSED):]: int(v) for k, v in values.items() if k.startswith(_REFUSED)}
            return cls(values["mode"], values.get("reason", ""), int(last) if last else None, published, *rates,
                       max(changes, 0), int(accepted) if accepted else None,
                       {r: n for r, n in refused.items() if n >= 0})
        except (KeyError, ValueError):
            return None


def lost_exactly(published: dict[str, int], recorded: dict[str, int]) -> dict[str, int]:
    """Per announced stream, the samples its writer published that a record does not hold: ``published −
    recorded`` (only the announcing writer's messages count as recorded). Never negative: a record holding more
    than was announced (a writer that went on after announcing) counts none lost."""
    return {t: max(int(n) - int(recorded.get(t, 0)), 0) for t, n in published.items()}


class SeqTracks:
    """Samples lost per writer on one topic, told apart by their publication sequence numbers (no GIDs).

    Each writer numbers its samples 1, 2, 3, …; the messages of a topic form one track per writer. A message
    numbered ``seq`` continues the track whose last number is ``seq - 1`` (the most recently active one when
    several are); without one, it continues the nearest track below it within ``max_gap``, and the numbers
    skipped are lost; without that either, it starts a track (a new writer, or one the reader joined late:
    what it sent before is not counted). Tracks never time out (a paused run resumes its own numbering);
    beyond ``max_tracks`` the longest-silent one is dropped.

    The *partner* (the experiment's writer, as :class:`Partner` but tracking every writer) is the first
    track, and the track of the next message after it has been silent for ``timeout_s``.
    """

    def __init__(self, *, max_gap: int = 10_000, max_tracks: int = 16, timeout_s: float = 2.0) -> None:
        self.max_gap, self.max_tracks, self.timeout_s = int(max_gap), int(max_tracks), float(timeout_s)
        self._tracks: list[list] = []  # [last seq, last use (a counter), id, last time [s]]
        self._use = 0
        self._ids = 0
        self.lost = 0
        self.partner: list | None = None
        self.pairings = 0
        self.track_id = 0  # the track of the last message added (its writer)

    @property
    def partner_last(self) -> int | None:
        """The partner's last sequence number (None before the first message)."""
        return None if self.partner is None else self.partner[0]

    @property
    def partner_id(self) -> int | None:
        """The partner's track id (None before the first message)."""
        return None if self.partner is None else self.partner[2]

    def last_of(self, track_id: int) -> int | None:
        """The last sequence number of the track ``track_id`` (None: no such track, or it was dropped)."""
        return next((t[0] for t in self._tracks if t[2] == track_id), None)

    def ending_at(self, seq: int) -> int | None:
        """The track whose last number is ``seq`` (the partner's if it is one of them; None: none is)."""
        if self.partner is not None and self.partner[0] == seq:
            return self.partner[2]
        return next((t[2] for t in self._tracks if t[0] == seq), None)

    def add(self, seq: int, now_s: float = 0.0) -> tuple[bool, int]:
        """Account for the message numbered ``seq``: (whether it is the partner's, samples lost just before it)."""
        self._use += 1
        best, gap = None, 0
        for track in self._tracks:
            last = track[0]
            if last == seq - 1:
                if best is None or gap or track[1] > best[1]:
                    best, gap = track, 0
            elif last < seq <= last + self.max_gap and (best is None or (gap and last > best[0])):
                best, gap = track, seq - last - 1
        if best is None:
            if len(self._tracks) >= self.max_tracks:
                oldest = min((t for t in self._tracks if t is not self.partner), key=lambda t: t[1])
                self._tracks.remove(oldest)
            self._ids += 1
            best = [seq, 0, self._ids, now_s]
            self._tracks.append(best)
        if self.partner is None or (best is not self.partner and now_s - self.partner[3] > self.timeout_s):
            self.partner = best
            self.pairings += 1
        best[0], best[1], best[3] = seq, self._use, now_s
        self.lost += gap
        self.track_id = best[2]
        return best is self.partner, gap

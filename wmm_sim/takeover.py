"""Takeover detection on one command stream, ROS-free (docs/safety.md, "A second controller").

The sim accepts the commands of one writer, its *partner* (:class:`wmm_control.protocol.Partner`), told apart by
DDS publication sequence numbers only: rclpy 7.1.6 gives no publisher GID and the wheels' Fast DDS no
DDS-Security. A rogue that numbers itself inside the partner's window and copies the echo is accepted as the
partner, and the real controller's commands are refused as ``foreign_publisher`` from then on. That cannot be
prevented without writer identities; it can be seen. :class:`TakeoverWatch` raises it on either of two signs:

- **a contest**: a writer other than the partner keeps numbering at a fixed distance from it (the same
  ``partner's last − seq``, ±1, on ``CONTEST_STEPS`` distinct sim steps with no more than ``CONTEST_GAP`` steps
  between two of them). Two writers advancing together, one command per step each, are two controllers
  answering the same states — the displaced one after a takeover, or a second controller started by mistake.
  Whichever the sim follows, the run is not what one controller did. A burst through the partner's numbers
  (a flood, a `ros2 topic pub` loop) changes that distance with every message and is not a contest; it is a
  sustained foreign rate (:meth:`TakeoverWatch.sustained_foreign`), an ERROR of its own while it lasts.
- **a jump** (lockstep only): an accepted answer numbered beyond every number the sim saw since the last one.
  In lockstep a single controller publishes one command per state, each reaches the sim (reliable, deeper than
  the states in flight), so skipped numbers mean the writer followed is not the one numbered before. Realtime
  readers keep the newest commands and may skip numbers, so there the contest alone decides.

Each detection is one *partner change* (also counted as a pairing); an episode lasts while foreign commands keep
coming (the displaced writer's distance drifts when it skips states it read too late) and ends after
``CONTEST_GAP`` steps without one, so a second takeover later counts again. What it cannot catch: a rogue that
stops the real controller first (one writer again: a normal-looking pairing after a silence), or one that
answers only some states, fewer than ``CONTEST_STEPS`` close together.
"""

from __future__ import annotations

from collections import OrderedDict, deque

__all__ = ["TakeoverWatch", "CONTEST_STEPS", "CONTEST_GAP", "FOREIGN_REPORTS", "FOREIGN_RATE_MIN"]

CONTEST_STEPS = 20  # distinct sim steps with a foreign writer at a fixed distance from the partner: a contest
CONTEST_GAP = 50  # [steps] at most between two of them (a quiet contest ends after this many)
MAX_ANCHORS = 256  # distances followed at once (a flood brings one per message: the oldest are forgotten)
FOREIGN_REPORTS = 3  # consecutive status reports (about 1 s each) ...
FOREIGN_RATE_MIN = 10  # ... with at least this many foreign commands each: a sustained foreign rate


class TakeoverWatch:
    """Watches one command stream for a second writer answering alongside the partner.

    The host calls :meth:`foreign` for each message refused as foreign (its sequence number, the partner's
    last accepted one, the sim step now), :meth:`seen` for each message within the partner's window, and
    :meth:`accepted` for each accepted one; :attr:`changes` counts the partner changes found, :attr:`line` says
    the last one (kept for the rest of the run: the sim's status stays ERROR).
    """

    def __init__(self, topic: str, *, jumps: bool, contest_steps: int = CONTEST_STEPS,
                 contest_gap: int = CONTEST_GAP) -> None:
        self.topic = topic
        self.jumps = bool(jumps)
        self.contest_steps, self.contest_gap = int(contest_steps), int(contest_gap)
        self.changes = 0  # partner changes found (contests + jumps)
        self.line = ""  # the last one, in words ('' = none)
        self.foreign_total = 0
        # distance → [last step, distinct steps, first step], least recently seen first: a flood brings a new
        # distance per message, so forgetting the oldest must be O(1) (a min() over 256 per message made the
        # lockstep sim 10,000 × 256 steps slower through test_rogue's burst: its controller fell silent for 2 s)
        self._anchors: OrderedDict[int, list[int]] = OrderedDict()
        self._jump_step: int | None = None  # the sim step of the last jump found
        self._active: int | None = None  # the distance of the contest in progress
        self._active_last = 0  # the sim step of its latest foreign command
        self._seen = 0  # messages within the window since the last accepted one
        self._rates: deque[int] = deque(maxlen=FOREIGN_REPORTS)  # foreign messages per report
        self._at_report = 0

    # -- signs --------------------------------------------------------------------------------------------
    def foreign(self, seq: int | None, last: int | None, step: int) -> bool:
        """A message numbered ``seq`` was refused as foreign while the partner's last number was ``last``, at sim
        step ``step``. True when this makes a (new) contest."""
        self.foreign_total += 1
        if self._active is not None:  # a contest in progress goes on while foreign commands keep coming (the
            if step - self._active_last > self.contest_gap:  # displaced writer's distance drifts as it skips
                self._active = None  # states it did not read in time); quiet for contest_gap steps: it ended
            else:
                self._active_last = step
        if seq is None or last is None:
            return False
        d = last - seq
        anchor = next((a for a in (d, d - 1, d + 1) if a in self._anchors), None)
        if anchor is None:
            if len(self._anchors) >= MAX_ANCHORS:
                self._anchors.popitem(last=False)
            self._anchors[d] = [step, 1, step]
            return False
        self._anchors.move_to_end(anchor)
        entry = self._anchors[anchor]
        if step == entry[0]:
            return False  # the same step (a re-offer answered again, a burst): not a new sign
        if step - entry[0] <= self.contest_gap:
            entry[1] += 1
        else:
            entry[1], entry[2] = 1, step
        entry[0] = step
        if entry[1] < self.contest_steps or self._active is not None:
            return False
        self._active, self._active_last = anchor, step
        if self._jump_step is not None and self._jump_step >= entry[2] - self.contest_gap:
            return False  # the displaced writer of the takeover its jump already counted: the same change
        self._raise(f"a second writer on {self.topic} numbers {anchor} behind the partner at {entry[1]} steps "
                    f"(two controllers answering the same states; {self.foreign_total} commands refused as "
                    f"foreign_publisher so far)")
        return True

    def seen(self) -> None:
        """A message within the partner's window that was not accepted (a late answer, a refused one)."""
        self._seen += 1

    def accepted(self, seq: int | None, last: int | None, step: int, *, pairing: bool) -> bool:
        """The message numbered ``seq`` was accepted after ``last`` at sim step ``step`` (``pairing``: it paired
        anew, first message or after a silence). True when it jumped (lockstep)."""
        seen, self._seen = self._seen, 0
        if not self.jumps or pairing or seq is None or last is None:
            return False
        skipped = seq - last - 1 - seen
        if skipped <= 0:
            return False
        self._jump_step = step
        self._raise(f"the partner's numbering on {self.topic} jumped from {last} to {seq} ({skipped} numbers "
                    f"never seen: another writer's answer was taken)")
        return True

    def _raise(self, line: str) -> None:
        self.changes += 1
        self.line = f"controller takeover suspected: {line}"

    # -- the foreign rate ---------------------------------------------------------------------------------------
    def report(self) -> None:
        """Once per status report: closes the interval of :meth:`sustained_foreign`."""
        self._rates.append(self.foreign_total - self._at_report)
        self._at_report = self.foreign_total

    def sustained_foreign(self) -> str:
        """'' or one line: foreign commands kept coming, at least FOREIGN_RATE_MIN in each of the last
        FOREIGN_REPORTS reports."""
        rates = self._rates
        if len(rates) < rates.maxlen or min(rates) < FOREIGN_RATE_MIN:
            return ""
        return (f"a second writer on {self.topic}: {self.foreign_total} commands refused as foreign_publisher, "
                f"{rates[-1]} since the last report")

    def reset(self) -> None:
        """A new run (``~/reset``): the episode state is forgotten, the counts stay."""
        self._anchors.clear()
        self._active = self._jump_step = None
        self._seen = 0

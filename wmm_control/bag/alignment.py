"""A bag's streams on its state timeline: which law tick and which command belong to each state (ROS-free).

The timeline is the sorted, distinct /joint_states stamps S_0 < S_1 < … of the run. For each state S_r:

- its **tick**: the first internals row stamped S_r (the law run on that state when it was new); when the law
  did not run on S_r, the first row of the latest earlier stamp (the state is *held*: the controller's signals
  stay those of its last tick); none before the first tick;
- **answered**: a command stamped S_r exists (else the state's answer is late or missing: whatever is in force
  answers an older state);
- its **command in force**, the one the sim applies from S_r on: in lockstep the (first) answer to S_r, the
  one the sim stepped on (for a state never answered, the newest earlier command); in realtime the newest
  command stamped *before* S_r (of one stamp, the last recorded; the exception: the state of t = 0 with
  ``wait_for_controller``, where the sim starts stepping on its first answer); none before the first command.
  In realtime that is an approximation: the sim applies the answer to S_r from S_r on when it arrived before
  the deadline of the next state (it steps ahead on it), else the newest earlier one, which the stamps alone
  do not tell (the time series' applied torque is the next state's recorded effort where the bag has it);
- **zero effort**: no command in force, or the one in force has all efforts exactly 0 (the controller's safe
  answer when its state is stale or invalid, the window does not cover it, or the law failed).

The sim's watchdog (zero effort when the newest command is older than ``command_timeout`` of *wall* time) is
not visible in the stamps; the sim counts it (``watchdog_steps`` on /diagnostics), and a state published
every step records it in its successor's effort.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Alignment", "align", "row_period_ns"]


@dataclass(frozen=True)
class Alignment:
    """Per state of the timeline (arrays of its length); indices into the sorted tick / command arrays."""

    tick: np.ndarray  # int: the state's tick (first row of its stamp, or of the latest earlier one); −1 = none yet
    held: np.ndarray  # bool: the tick is from an earlier state (the law did not run on this one)
    command: np.ndarray  # int: the command in force from the state on; −1 = none
    answered: np.ndarray  # bool: a command stamped with this state's stamp exists
    zero: np.ndarray  # bool: zero effort in force (no command yet, or an all-zero one)


def align(state_ns: np.ndarray, tick_ns: np.ndarray, cmd_ns: np.ndarray, cmd_tau: np.ndarray, *,
          own_answer: np.ndarray) -> Alignment:
    """The :class:`Alignment` of states ``state_ns`` (sorted, distinct) with the internals rows ``tick_ns`` and
    the commands ``cmd_ns`` / ``cmd_tau`` (commands × actuators), both sorted by stamp (stable: equal stamps in
    the order recorded). ``own_answer`` (per state): its own answer is the command in force from it on
    (lockstep; realtime: the state of t = 0 with ``wait_for_controller``), else the newest earlier one is."""
    last = np.searchsorted(tick_ns, state_ns, side="right") - 1  # the last row stamped at or before S_r
    has = last >= 0
    tick = np.full(len(state_ns), -1, dtype=np.int64)
    tick[has] = np.searchsorted(tick_ns, tick_ns[last[has]], side="left")  # the first row of that stamp
    held = np.zeros(len(state_ns), dtype=bool)
    held[has] = tick_ns[tick[has]] != state_ns[has]
    answered = np.isin(state_ns, cmd_ns)
    first = np.searchsorted(cmd_ns, state_ns, side="left")  # the first command stamped S_r, if answered
    command = np.where(own_answer & answered, first, first - 1)  # else the last one stamped before S_r
    zero = command < 0
    if len(cmd_ns):
        zero |= np.all(cmd_tau[np.maximum(command, 0)] == 0.0, axis=1)
    return Alignment(tick=tick, held=held & has, command=command, answered=answered, zero=zero)


def row_period_ns(state_ns: np.ndarray, dt_ns: int, every: int) -> tuple[int, bool, bool]:
    """(period of the state timeline [ns], every state on the sim's dt grid, the period is the parameters'):
    ``every · dt`` when the states lie on the dt grid and their median interval agrees (or there is one
    state), else the median interval."""
    diffs = np.diff(state_ns)
    median = int(np.median(diffs)) if len(diffs) else 0
    on_grid = dt_ns > 0 and bool(np.all(state_ns % dt_ns == 0))
    if on_grid and median in (0, every * dt_ns):
        return every * dt_ns, True, True
    return median, on_grid, False

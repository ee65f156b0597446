"""wmm_sim.fair_lock.FairLock: a stepping thread that takes the lock back to back never starves a caller.

Counted in steps, not timed: the caller's acquisition must come within a few steps of the stepping thread. The
same loop with a plain RLock let a caller in after up to 1,700 steps here (the CI failure behind this lock: the
sim's /diagnostics report starved for 15 s while its realtime thread ran behind)."""

from __future__ import annotations

import threading

from wmm_sim.fair_lock import FairLock


def _busy() -> None:
    x = 0
    for i in range(3000):  # ~0.1 ms of Python holding the lock and the GIL
        x += i


def _steps_per_acquisition(lock, yield_between: bool, rounds: int = 30) -> list[int]:
    """Start a stepping thread (lock held for each step, no sleep between steps); acquire the lock `rounds`
    times from this thread; return how many steps the stepping thread made during each acquisition."""
    steps = [0]
    stop = threading.Event()
    started = threading.Event()

    def stepper():
        while not stop.is_set():
            with lock:
                _busy()
            steps[0] += 1
            started.set()
            if yield_between:
                lock.yield_to_waiters()

    thread = threading.Thread(target=stepper, daemon=True)
    thread.start()
    started.wait(10.0)
    out = []
    try:
        for _ in range(rounds):
            s0 = steps[0]
            with lock:
                out.append(steps[0] - s0)
            stop.wait(0.002)
    finally:
        stop.set()
        thread.join(10.0)
    return out


def test_a_waiting_caller_gets_the_lock_within_two_steps():
    waits = _steps_per_acquisition(FairLock(), yield_between=True)
    assert max(waits) <= 2, waits  # the step in progress when it asked, at most one more


def test_the_lock_is_reentrant_and_counts_its_waiters():
    lock = FairLock()
    with lock:
        with lock:  # a callback run by the stepping thread itself (drain) takes it again
            assert lock.waiting == 0
    got = threading.Event()
    with lock:
        t = threading.Thread(target=lambda: (lock.__enter__(), got.set(), lock.__exit__(None, None, None)))
        t.start()
        while lock.waiting == 0 and t.is_alive():
            t.join(0.001)
        assert lock.waiting == 1 and not got.is_set()  # announced, blocked
    t.join(10.0)
    assert got.is_set() and lock.waiting == 0
    lock.yield_to_waiters()  # nobody waits: returns at once

"""SIGINT and SIGTERM end every node process with exit code 0 and no traceback, whatever is in flight.

20 rounds; in each the four nodes (recorder, controller, reference, lockstep sim of an endless run) start
together and each gets SIGINT or SIGTERM (alternating by round) at its own random moment (seeded, one per
0.195 s stratum of 0.1–4 s for every node, shuffled over the rounds) — during its imports, its start-up, the
handshake or the run. So every node is signalled at 20 moments, 10 with each signal. (The first ~50 ms of a process are the interpreter's
own start-up, before any code of the package runs: not covered, see docs/safety.md.)
"""

from __future__ import annotations

import signal
import time
from pathlib import Path

import numpy as np
import pytest

from stack_observer import start_node

pytestmark = pytest.mark.timeout(600)

CONFIG = Path("config/paper_fig5_9.yaml").resolve()
NODES = ("recorder_node", "controller_node", "reference_node", "sim_node")
ROUNDS = 20


def test_signals_at_random_moments_exit_cleanly(tmp_path, private_domain):
    rng = np.random.default_rng(20261215)
    strata = {n: rng.permutation(0.1 + (np.arange(ROUNDS) + rng.uniform(size=ROUNDS)) * 3.9 / ROUNDS) for n in NODES}
    failures, moments = [], {n: [] for n in NODES}
    for r in range(ROUNDS):
        sig = signal.SIGINT if r % 2 == 0 else signal.SIGTERM
        logs = tmp_path / f"round{r:02d}"
        params = {"recorder_node": [f"output:={logs / 'bag'}"], "sim_node": ["duration:=0.0"]}
        due = {n: float(strata[n][r]) for n in NODES}
        procs = {n: start_node(n, CONFIG, logs, *params.get(n, [])) for n in NODES}
        t0 = time.monotonic()
        for name in sorted(NODES, key=due.get):
            time.sleep(max(0.0, t0 + due[name] - time.monotonic()))
            procs[name].proc.send_signal(sig)
            moments[name].append(round(due[name], 2))
        for name, proc in procs.items():
            if not proc.wait(20.0):
                proc.proc.kill()
                proc.wait(5.0)
                failures.append(f"round {r} {name} ({sig.name} at {due[name]:.2f} s): did not exit")
                continue
            text = proc.log.read_text(errors="replace")
            if proc.returncode != 0 or "Traceback" in text:
                failures.append(f"round {r} {name} ({sig.name} at {due[name]:.2f} s): exit {proc.returncode}\n"
                                f"{proc.tail(20)}")
    print("\nsignal moments [s]: " + "; ".join(f"{n} {sorted(m)}" for n, m in moments.items()))
    assert not failures, "\n".join(failures)

"""Shared test setup.

DDS must never leave this machine, and parallel test runs must not see each other's topics.
rclpy reads ``ROS_AUTOMATIC_DISCOVERY_RANGE`` and ``ROS_DOMAIN_ID`` when a context is created, and
processes started by tests inherit this environment, so the defaults are set here, at import:
pytest imports this file before it imports any test module, hence before anything imports rclpy.
``setdefault`` keeps values that the caller (``make test``, ``.ci/run``, a developer) chose.
The domain id is derived from the pid so that two pytest runs on one machine use different domains;
it stays within 1..100, where the DDS ports are clear of Linux's ephemeral port range.
"""

import os

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))


import itertools  # noqa: E402

import pytest  # noqa: E402 - after the environment above

_DOMAIN_HOPS = itertools.count(1)


@pytest.fixture
def private_domain(monkeypatch):
    """A ROS domain of this test's own (1..100, hopping from the session's by a stride of 37): the stacks of the
    multi-process tests never see the participants earlier tests left behind (a SIGKILLed node stays on the
    graph until its DDS lease runs out) nor each other. Set before the test creates any context or process."""
    base = int(os.environ["ROS_DOMAIN_ID"])
    dom = 1 + (base - 1 + 37 * next(_DOMAIN_HOPS)) % 100
    if dom == base:
        dom = 1 + dom % 100
    monkeypatch.setenv("ROS_DOMAIN_ID", str(dom))
    return dom


@pytest.fixture
def context():
    """A private rclpy context for one test (initialised, shut down after it)."""
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)



def _processes_marked(marker: str) -> list[int]:
    """Pids of the processes whose environment holds WMM_TEST_ID=marker (the test's children, theirs too)."""
    want = f"WMM_TEST_ID={marker}".encode()
    pids = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) == os.getpid():
            continue
        try:
            with open(f"/proc/{entry}/environ", "rb") as f:
                if want not in f.read().split(b"\0"):
                    continue
            with open(f"/proc/{entry}/cmdline", "rb") as f:
                if b"multiprocessing.resource_tracker" in f.read():  # the test process' own helper (a local
                    continue  # campaign's spawn pool): lives as long as pytest, joins no ROS graph
            pids.append(int(entry))
        except OSError:
            continue
    return pids


@pytest.fixture(autouse=True)
def _no_process_outlives_its_test(request):
    """Every process a test starts inherits WMM_TEST_ID; one still running after the test (a node orphaned by a
    killed `wmm demo`, say) would join the next tests' stacks on this domain as a second controller or sim:
    it is killed, with a warning, so that one failing test cannot make others fail."""
    import signal
    import warnings

    marker = f"{os.getpid()}-{id(request.node)}"
    os.environ["WMM_TEST_ID"] = marker
    yield
    left = _processes_marked(marker)
    for pid in left:
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    if left:
        warnings.warn(f"{request.node.nodeid} left {len(left)} process(es) running: killed")


@pytest.fixture(scope="session")
def realtime_recording(tmp_path_factory):
    """One short realtime run of the whole stack, recorded once per session (`wmm demo`, 0.5 s of sim time, on
    this session's domain): the bag the partial bags of test/partial_bags.py are derived from. With
    ``WMM_RECORDING=BAG`` that bag instead (to replay a failure on the recording it was found on)."""
    from pathlib import Path

    from partial_bags import read_recording, record_realtime_run

    given = os.environ.get("WMM_RECORDING")
    bag = Path(given) if given else record_realtime_run(tmp_path_factory.mktemp("recording") / "run", 0.5)
    return read_recording(bag)

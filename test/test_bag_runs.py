"""One run per bag (docs/ros_interface.md, "One run per bag"), with the nodes as processes (lockstep,
config/paper_fig5_9.yaml).

- ``~/reset`` mid-run: the recorder closes the bag at the reset's /clock and goes on in ``bag_run2``; each bag's
  /clock runs forward only, the first ends with ``wmm.run_end`` (reason reset, next bag_run2), the second begins
  with ``wmm.run_start``; `wmm analyze` takes each: the run after the reset is complete (exit 0), the one before
  it incomplete (exit 1), neither with a stamp carrying two states.
- The sim SIGKILLed and a new one started, ``stop_on_sim_exit`` true (the default): the recorder ends the bag
  with the run it followed and exits 0 (before, it went on recording the second sim into the same bag);
  ``stop_on_sim_exit`` false: the second sim's run goes into ``bag_run2``, complete.
Every bag passes mcap's own CRC validation.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from std_srvs.srv import Trigger

from stack_observer import Observer, start_node
from wmm_control.cli import main as wmm

pytestmark = [pytest.mark.timeout(300), pytest.mark.slow]

CONFIG = Path("config/paper_fig5_9.yaml").resolve()
RECORDER = "wmm_recorder"


@pytest.fixture
def stack(tmp_path, private_domain):
    started = []

    def start(name: str, *params: str, tag: str = ""):
        node = start_node(name, CONFIG, tmp_path / "logs", *params, tag=tag)
        started.append(node)
        return node

    obs = Observer()
    yield start, obs
    for node in reversed(started):
        node.stop(grace_s=5.0)
    obs.close()


def _custom(bag: Path) -> dict:
    return yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]["custom_data"]


def _clock_times(bag: Path) -> list[int]:
    """The /clock log times of a bag in file order, read by mcap with every CRC checked."""
    (f,) = bag.glob("*.mcap")
    with f.open("rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        return [m.log_time for _, ch, m in reader.iter_messages(log_time_order=False) if ch.topic == "/clock"]


def _one_run(bag: Path) -> None:
    t = _clock_times(bag)
    assert t and all(b > a for a, b in zip(t, t[1:])), f"{bag}: /clock goes back or repeats"


def _analyze(bag: Path, out: Path, capsys) -> tuple[int, str]:
    code = wmm(["analyze", str(bag), "--out", str(out), "--no-figures"])
    text = capsys.readouterr()
    return code, text.out + text.err


def _reset(obs: Observer) -> None:
    client = obs.node.create_client(Trigger, "/wmm_sim/reset")
    assert obs.spin_until(client.service_is_ready, 30.0)
    future = client.call_async(Trigger.Request())
    assert obs.spin_until(future.done, 30.0) and future.result().success, future.result()


def test_a_reset_ends_the_bags_run_and_the_next_run_gets_a_bag_of_its_own(stack, tmp_path, capsys):
    start, obs = stack
    bag = tmp_path / "bag"
    rec = start("recorder_node", f"output:={bag}")
    start("reference_node")
    start("controller_node")
    sim = start("sim_node", "duration:=2.0", f"wait_for_subscribers:=[{RECORDER}]")
    assert obs.spin_until(lambda: obs.sim_ns >= 700_000_000, 120.0), "the run did not start"
    _reset(obs)
    assert sim.wait(120.0) and sim.returncode == 0
    assert rec.wait(120.0) and rec.returncode == 0, rec.tail()
    second = tmp_path / "bag_run2"
    first_end, second_start = json.loads(_custom(bag)["wmm.run_end"]), json.loads(_custom(second)["wmm.run_start"])
    assert first_end["reason"] == "reset" and first_end["next"] == "bag_run2" and first_end["at_sim_time_s"] >= 0.7
    assert second_start == {"reason": "reset", "run": 2, "previous": "bag"}
    for b in (bag, second):
        _one_run(b)
    code, text = _analyze(second, tmp_path / "a2", capsys)
    assert code == 0 and "two different states" not in text, text
    code, text = _analyze(bag, tmp_path / "a1", capsys)
    assert code == 1 and "two different states" not in text and "reset" in text and "bag_run2" in text, text


@pytest.mark.parametrize("stop_on_sim_exit", [True, False])
def test_a_restarted_sim_ends_the_bags_run(stack, tmp_path, capsys, stop_on_sim_exit):
    start, obs = stack
    bag = tmp_path / "bag"
    rec = start("recorder_node", f"output:={bag}", f"stop_on_sim_exit:={str(stop_on_sim_exit).lower()}")
    start("reference_node")
    start("controller_node")
    first = start("sim_node", "duration:=0.0", f"wait_for_subscribers:=[{RECORDER}]")  # until stopped
    assert obs.spin_until(lambda: obs.sim_ns >= 700_000_000, 120.0), "the run did not start"
    first.proc.kill()
    obs.spin_for(5.0)  # (longer than the recorder's 2 s partner timeout, with room for a recorder behind on a
    # loaded machine: it times the silence from the last message it took; within 2 s the new sim is a second
    # writer, the known limit of docs/ros_interface.md "One run per bag")
    second = start("sim_node", "duration:=1.0", f"wait_for_subscribers:=[{RECORDER}]", tag="_2")
    assert second.wait(120.0) and second.returncode == 0, second.tail()
    if stop_on_sim_exit:
        assert rec.wait(120.0) and rec.returncode == 0, rec.tail()  # ended with the sim it followed
        assert not (tmp_path / "bag_run2").exists()
        end = json.loads(_custom(bag)["wmm.run_end"])
        assert end["reason"] == "restart" and end["next"] is None, end
    else:
        obs.spin_for(2.0)  # (the end of the second run reaches the recorder)
        assert rec.stop(grace_s=30.0) == 0, rec.tail()
        nxt = tmp_path / "bag_run2"
        assert json.loads(_custom(bag)["wmm.run_end"])["next"] == "bag_run2"
        _one_run(nxt)
        code, text = _analyze(nxt, tmp_path / "a2", capsys)
        assert code == 0 and "two different states" not in text, text
    _one_run(bag)
    code, text = _analyze(bag, tmp_path / "a1", capsys)
    assert code == 1 and "two different states" not in text and "restart" in text, text

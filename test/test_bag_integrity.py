"""Bag integrity (issue 25, parts 2, 3, 7b): the writer's MCAP CRCs, what the readers do with a damaged bag, the
bounded reading of metadata.yaml, and `wmm bag repair` of a bag with a damaged chunk.

The bag is a real one of the repo's BagWriter (test/bag_fake_stack.py BagScript): a complete lockstep run of
1 s (5 topics, 1000 steps, 5001 messages; five chunks: four of 0.25 s, then the last /clock). Every tool is
called through ``wmm_control.cli.main`` in this process (exit code, stderr)."""

import random
import struct
import time
import zlib
from pathlib import Path

import pytest
import yaml
from bag_fake_stack import BagScript, values
from mcap.reader import make_reader
from mcap.records import Chunk, DataEnd, Footer
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader

from wmm_control.bag.recorded_topics import STACK_TOPICS
from wmm_control.bag.writer import BagWriter
from wmm_control.cli import main as wmm
from wmm_control.scenario import load_scenario

STEPS, DT = 1000, 0.001
SCENARIO = ["sim.duration=1.0"]
TOPICS = ("/clock", "/joint_states", "/odom", "/wmm_controller/joint_commands", "/wmm_controller/internals")


def write_bag(path: Path) -> Path:
    """The lockstep run: per step k the clock, the state (the torque of k − 1), the answer and its tick."""
    bag = BagScript(path, DT)
    for k in range(STEPS):
        bag.clock(k)
        bag.state(k, values(k - 1, DT)["tau"] if k else [0.0] * 4)
        bag.command(k, values(k, DT)["tau"])
        bag.internals(k)
    bag.clock(STEPS)
    bag.close({"wmm.scenario": "paper_fig5_9", "wmm.lost": "{}",
               "wmm.params": yaml.safe_dump(load_scenario("config/paper_fig5_9.yaml", SCENARIO).to_params_file())})
    return path


@pytest.fixture(scope="module")
def pristine(tmp_path_factory) -> Path:
    return write_bag(tmp_path_factory.mktemp("integrity") / "bag")


@pytest.fixture
def bag(pristine, tmp_path) -> Path:
    """A copy of the pristine bag, for a test to damage."""
    out = tmp_path / "bag"
    out.mkdir()
    for f in pristine.iterdir():
        (out / f.name).write_bytes(f.read_bytes())
    return out


def mcap_of(bag: Path) -> Path:
    return bag / f"{bag.name}.mcap"


def records(f: Path) -> list:
    """Every record of the file (chunks whole), in file order, through mcap's own reader."""
    with open(f, "rb") as stream:
        return list(StreamReader(stream, emit_chunks=True).records)


def chunk_offsets(f: Path) -> list[tuple[int, int]]:
    """(offset, length) of every chunk record, from mcap's summary."""
    with open(f, "rb") as stream:
        return [(c.chunk_start_offset, c.chunk_length) for c in make_reader(stream).get_summary().chunk_indexes]


def mcap_count(f: Path) -> dict[str, int]:
    """Messages per topic, as mcap's reader reads them with every CRC validated."""
    counts: dict[str, int] = {}
    with open(f, "rb") as stream:
        for _, channel, _ in make_reader(stream, validate_crcs=True).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts


def flip(f: Path, at: int, n: int) -> None:
    raw = bytearray(f.read_bytes())
    raw[at:at + n] = bytes(b ^ 0xA5 for b in raw[at:at + n])
    f.write_bytes(raw)


def tool(capsys, name: str, bag: Path, tmp_path: Path) -> tuple[int, str]:
    """`wmm analyze|render|replay|bag repair BAG` in this process: (exit code, stderr); timed (≤ 30 s)."""
    argv = {"analyze": ["analyze", str(bag), "--out", str(tmp_path / "an"), "--no-figures"],
            "render": ["render", str(bag), "--out", str(tmp_path / "clip.gif")],
            "replay": ["replay", str(bag), "--no-wait"],
            "repair": ["bag", "repair", str(bag)]}[name]
    t0 = time.monotonic()
    code = wmm(argv)
    assert time.monotonic() - t0 < 30
    return code, capsys.readouterr().err


def assert_one_line(err: str, *parts: str) -> None:
    assert err.count("\n") == 1 and err.endswith("\n") and "Traceback" not in err, err
    for part in parts:
        assert part in err, err


def test_the_writer_computes_every_crc_and_mcap_validates_them(pristine):
    """Chunk, data-section and summary CRCs nonzero; mcap's reader validates the chunks and the data section;
    the summary CRC is zlib's CRC-32 of the summary through the footer's summary_offset_start."""
    f = mcap_of(pristine)
    recs = records(f)
    chunks = [r for r in recs if isinstance(r, Chunk)]
    assert len(chunks) == 5 and all(c.uncompressed_crc for c in chunks)
    (data_end,) = [r for r in recs if isinstance(r, DataEnd)]
    (footer,) = [r for r in recs if isinstance(r, Footer)]
    assert data_end.data_section_crc and footer.summary_crc
    with open(f, "rb") as stream:  # the non-seeking reader checks the data-section CRC
        assert sum(1 for _ in StreamReader(stream, validate_crcs=True).records) > 5000
    assert mcap_count(f) == {t: STEPS + (t == "/clock") for t in TOPICS}
    raw = f.read_bytes()
    end = len(raw) - 8 - 4
    assert zlib.crc32(raw[footer.summary_start:end]) == footer.summary_crc
    with open(f, "rb") as stream:  # mcap-ros2-support decodes every message (its own CDR decoder)
        decoded = make_reader(stream, decoder_factories=[DecoderFactory()], validate_crcs=True)
        assert sum(1 for _ in decoded.iter_decoded_messages()) == STEPS * len(TOPICS) + 1
    with Reader(pristine) as reader:  # and rosbags reads the rosbag2 bag (metadata.yaml, counts)
        assert reader.message_count == STEPS * len(TOPICS) + 1


def test_the_writer_is_deterministic(pristine, tmp_path):
    """The same messages (the same bytes: rclpy's serializer leaves CDR padding uninitialised) → the same file,
    CRCs included."""
    with open(mcap_of(pristine), "rb") as stream:
        msgs = [(ch.topic, m.log_time, m.data) for _, ch, m in make_reader(stream).iter_messages()]
    files = []
    for i in range(2):
        writer = BagWriter(tmp_path / str(i) / "bag")
        conns = {t: writer.add_topic(t, STACK_TOPICS[t].msgtype, offered_qos=[STACK_TOPICS[t].qos]) for t in TOPICS}
        for topic, t_ns, data in msgs:
            writer.write(conns[topic], t_ns, data)
        writer.close()
        files.append(mcap_of(tmp_path / str(i) / "bag").read_bytes())
    assert files[0] == files[1]


def test_the_intact_bag_analyzes(bag, tmp_path, capsys):
    code, err = tool(capsys, "analyze", bag, tmp_path)
    assert code == 0, err


@pytest.mark.parametrize("name", ["analyze", "render", "replay"])
def test_a_damaged_chunk_is_one_line_exit_4_by_offset_and_topic(bag, tmp_path, capsys, name):
    """16 bytes flipped inside the second chunk: every reading tool exits 4 and names the chunk's offset and
    topics in one line, suggesting `wmm bag repair`."""
    at, length = chunk_offsets(mcap_of(bag))[1]
    flip(mcap_of(bag), at + length // 2, 16)
    code, err = tool(capsys, name, bag, tmp_path)
    assert code == 4
    assert_one_line(err, f"wmm {name}: integrity: ", f"chunk at byte {at} ", "/joint_states", "wmm bag repair")
    assert not (tmp_path / "an").exists() and not (tmp_path / "clip.gif").exists()


def test_a_damaged_summary_is_one_line_exit_4(bag, tmp_path, capsys):
    """8 bytes flipped in the summary (the index: schemas, channels, chunk indexes, statistics): exit 4, never
    metrics from a damaged index."""
    f = mcap_of(bag)
    (footer,) = [r for r in records(f) if isinstance(r, Footer)]
    flip(f, footer.summary_start + 40, 8)
    for name in ("analyze", "render"):
        code, err = tool(capsys, name, bag, tmp_path)
        assert code == 4
        assert_one_line(err, "the summary", "fails its CRC", "wmm bag repair")
    code, out = wmm(["bag", "repair", str(bag)]), capsys.readouterr().out
    assert code == 0 and "every chunk intact" in out and "INCOMPLETE" not in out, out
    assert mcap_count(f) == {t: STEPS + (t == "/clock") for t in TOPICS}


def test_an_old_bag_with_crcs_of_zero_still_reads(bag, tmp_path, capsys):
    """CRCs of 0 ("not computed", as rosbags writes them) are accepted."""
    f = mcap_of(bag)
    raw = bytearray(f.read_bytes())
    for at, _ in chunk_offsets(f):
        raw[at + 33:at + 37] = bytes(4)
    (footer,) = [r for r in records(f) if isinstance(r, Footer)]
    data_end = footer.summary_start - 13
    assert raw[data_end] == 0x0F
    raw[data_end + 9:data_end + 13] = bytes(4)
    raw[-12:-8] = bytes(4)
    f.write_bytes(raw)
    assert all(not c.uncompressed_crc for c in records(f) if isinstance(c, Chunk))
    code, err = tool(capsys, "analyze", bag, tmp_path)
    assert code == 0, err


def test_a_cut_off_bag_with_its_metadata_suggests_repair(bag, tmp_path, capsys):
    f = mcap_of(bag)
    f.write_bytes(f.read_bytes()[: f.stat().st_size * 2 // 3])
    for name in ("analyze", "render"):
        code, err = tool(capsys, name, bag, tmp_path)
        assert code == 2
        assert_one_line(err, f"wmm {name}: error: ", "cut off", "wmm bag repair")


def _random(bag: Path) -> None:
    rng = random.Random(25)
    (bag / "metadata.yaml").write_bytes(bytes(rng.randrange(256) for _ in range(3000)))


def _alias_bomb(bag: Path) -> None:
    lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]" for i in range(1, 10)]
    (bag / "metadata.yaml").write_text("\n".join(lines) + "\nrosbag2_bagfile_information: *a9\n")


def _tag(bag: Path) -> None:
    meta = bag / "metadata.yaml"
    meta.write_text(meta.read_text().replace("rosbag2_bagfile_information:\n",
                                             "rosbag2_bagfile_information: !!python/object:os.system\n", 1))


@pytest.mark.parametrize("damage, says", [(_random, "not UTF-8"), (_alias_bomb, "anchor &a0"),
                                          (_tag, "tag tag:yaml.org,2002:python/object:os.system")])
@pytest.mark.parametrize("name", ["analyze", "render", "replay", "repair"])
def test_a_hostile_metadata_yaml_is_one_line_exit_2(bag, tmp_path, capsys, damage, says, name):
    """Random bytes, a billion laughs, a Python tag: one line, exit 2, within the time bound of ``tool``."""
    damage(bag)
    code, err = tool(capsys, name, bag, tmp_path)
    assert code == 2
    assert_one_line(err, "error: ", "metadata.yaml", says)


def test_repair_keeps_every_message_of_the_intact_chunks(bag, capsys):
    """One damaged chunk: the repaired bag holds every message of the three others (mcap's count, CRCs
    validated), the report names the chunk, its topics and counts and calls the bag INCOMPLETE (exit 1), the
    original is kept aside, and `wmm analyze` calls the repaired bag incomplete (the loss in wmm.lost)."""
    f = mcap_of(bag)
    chunks = chunk_offsets(f)
    with open(f, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        per_chunk = []
        for c in summary.chunk_indexes:
            n: dict[str, int] = {}
            for _, channel, _ in reader.iter_messages(starting_at=c.message_start_time,
                                                      ending_at=c.message_end_time):
                n[channel.topic] = n.get(channel.topic, 0) + 1
            per_chunk.append(n)
    at, length = chunks[2]
    flip(f, at + length // 2, 16)
    code, out = wmm(["bag", "repair", str(bag)]), capsys.readouterr().out
    assert code == 1, out
    assert f"chunk at byte {at} " in out and "INCOMPLETE" in out and "complete (" not in out, out
    lost = per_chunk[2]
    assert all(f"{t} {n}" in out for t, n in lost.items()), out
    want = {t: STEPS + (t == "/clock") - lost.get(t, 0) for t in TOPICS}
    assert mcap_count(f) == want
    assert (bag / f"{f.name}.damaged").is_file()
    repaired = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]["custom_data"]
    assert "INCOMPLETE" in repaired["wmm.repaired"]
    code = wmm(["analyze", str(bag), "--out", str(bag.parent / "an"), "--no-figures"])
    assert code == 1 and "INCOMPLETE" in capsys.readouterr().err
    assert wmm(["bag", "repair", str(bag)]) == 0 and "nothing to repair" in capsys.readouterr().out


def test_a_flipped_record_length_is_never_read_as_complete(bag, tmp_path, capsys):
    """A chunk's record length flipped (the walk cannot go on): exit 4 from the readers, and the repair keeps the
    chunks before it and says INCOMPLETE."""
    f = mcap_of(bag)
    at, _ = chunk_offsets(f)[1]
    raw = bytearray(f.read_bytes())
    struct.pack_into("<Q", raw, at + 1, struct.unpack_from("<Q", raw, at + 1)[0] + 7)
    f.write_bytes(raw)
    code, err = tool(capsys, "analyze", bag, tmp_path)
    assert code == 4 and "wmm bag repair" in err, err
    code, out = wmm(["bag", "repair", str(bag)]), capsys.readouterr().out
    assert code == 1 and "INCOMPLETE" in out, out


def test_a_bag_cut_back_after_a_write_error_keeps_valid_crcs(pristine, tmp_path, monkeypatch):
    """A write error at the third chunk's flush: the writer cuts the file back to the second chunk and closes it;
    its data-section CRC is that of the bytes kept (the running CRC restored with the rest of the state)."""
    import errno

    import wmm_control.bag.writer as writer_module
    from wmm_control.bag.errors import BagError

    with open(mcap_of(pristine), "rb") as stream:
        msgs = [(ch.topic, m.log_time, m.data) for _, ch, m in make_reader(stream).iter_messages()]
    real, calls = writer_module.os.fdatasync, []

    def fdatasync(fd):
        calls.append(fd)
        if len(calls) == 3:
            raise OSError(errno.ENOSPC, "No space left on device")
        real(fd)

    monkeypatch.setattr(writer_module.os, "fdatasync", fdatasync)
    writer = BagWriter(tmp_path / "bag")
    conns = {t: writer.add_topic(t, STACK_TOPICS[t].msgtype, offered_qos=[STACK_TOPICS[t].qos]) for t in TOPICS}
    with pytest.raises(BagError, match="closed with what it holds"):
        for topic, t_ns, data in msgs:
            writer.write(conns[topic], t_ns, data)
    f = mcap_of(tmp_path / "bag")
    recs = records(f)
    assert sum(isinstance(r, Chunk) for r in recs) == 2
    with open(f, "rb") as stream:
        assert sum(1 for _ in StreamReader(stream, validate_crcs=True).records) > 2000
    assert sum(mcap_count(f).values()) == 2500

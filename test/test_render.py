"""`wmm render` (issue 17): a short headless run and the sample bag become videos that decode to the frames asked
for — the robot moves, the reference circle is drawn where the camera projects it, the least PPF margin shown is
metrics.json's ``ppf_min_margin`` —; a GIF decodes too; bad input and a missing OpenGL backend are one line and exit
2, and leave no file behind. Skipped, with the reason, where this machine has no EGL."""

import ctypes.util
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from wmm_control.cli import main as wmm

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "bags" / "sample_paper_fig5_9_2s"
CONFIG = "config/paper_fig5_9.yaml"
W, H = 160, 120  # small pictures: quick, and not the defaults (the size asked for is the size written)


@pytest.fixture(scope="module", autouse=True)
def egl():
    """Skip the module where no OpenGL context can be made offscreen (the message says what to install)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from wmm_control.model.description import load_description
    from wmm_control.render import RenderError
    from wmm_control.render.scene import SceneRenderer

    try:
        SceneRenderer(load_description("wmm_2_0.xml"), width=W, height=H).close()
    except RenderError as err:
        pytest.skip(f"no offscreen OpenGL here: {err}")


@pytest.fixture(scope="module")
def run_1s(tmp_path_factory):
    """A 1 s headless `wmm run` of the paper scenario."""
    out = tmp_path_factory.mktemp("run")
    assert wmm(["run", "--config", CONFIG, "--duration", "1.0", "--no-progress", "--json", "--out", str(out)]) == 0
    return out


def _frames(path: Path) -> tuple[tuple[int, int], list[np.ndarray]]:
    """(width, height) and the decoded RGB frames of a video."""
    import imageio_ffmpeg

    gen = imageio_ffmpeg.read_frames(str(path))
    meta = next(gen)
    w, h = meta["size"]
    return (w, h), [np.frombuffer(f, dtype=np.uint8).reshape(h, w, 3).copy() for f in gen]


def _moves(frames: list[np.ndarray]) -> int:
    """Pixels below the text box (the top quarter) that differ by more than 40 between the first and last frame."""
    a, b = (f[H // 4:].astype(int) for f in (frames[0], frames[-1]))
    return int(np.sum(np.max(np.abs(a - b), axis=2) > 40))


def _greenish(img: np.ndarray) -> np.ndarray:
    """Where a pixel has the reference's colour (green well above red and blue, after H.264's rounding)."""
    r, g, b = (img[..., k].astype(int) for k in range(3))
    return (g > 120) & (g > r + 50) & (g > b + 50)


def test_a_run_renders_the_robot_moving_and_the_reference_circle_where_the_camera_sees_it(run_1s, tmp_path):
    from wmm_control.bag.analysis import load_run
    from wmm_control.render import make_clip, render_clip
    from wmm_control.render.video import REFERENCE_RGBA

    assert REFERENCE_RGBA[1] > 0.6 > max(REFERENCE_RGBA[0], REFERENCE_RGBA[2])  # what _greenish looks for
    run = load_run(run_1s)
    clip = make_clip(run, fps=20)
    # the least margin shown at the last frame is metrics.json's, to the last bit (the same code on the same rows)
    assert clip.margin_min[-1] == run.metrics["ppf_min_margin"]
    assert np.all(np.diff(clip.margin_min) <= 0) and np.all(clip.margin >= clip.margin_min)
    out = tmp_path / "run.mp4"
    done = render_clip(clip, out, robot=run.robot, width=W, height=H)
    size, frames = _frames(out)
    assert size == (W, H) and len(frames) == done["frames"] == len(clip) >= 10
    assert all(f.shape == (H, W, 3) for f in frames)
    assert _moves(frames) > 20
    # the circle: a green pixel within 2 px of where the camera projects most points of it (the robot hides some),
    # and none at its centre (the floor)
    from wmm_sim.viz import RobotGeometry

    robot = RobotGeometry(run.robot)
    robot.set_state(run.ts["q"][0])
    z = float(robot.end_effector()[2])  # the height the reference is drawn at [m]
    ref = np.column_stack([clip.reference[::12], np.full(len(clip.reference[::12]), z)])
    px = np.rint(done["view"].pixels(ref, W, H)).astype(int)
    last = _greenish(frames[-1])
    seen = [bool(last[max(0, v - 2):v + 3, max(0, u - 2):u + 3].any()) for u, v in px if 0 <= u < W and 0 <= v < H]
    assert len(seen) == len(ref) and sum(seen) >= 0.8 * len(seen), seen
    cu, cv = np.rint(done["view"].pixels(np.array([[0.0, 0.0, z]]), W, H)[0]).astype(int)
    assert not last[cv - 3:cv + 4, cu - 3:cu + 4].any()


def test_the_sample_bag_renders_from_its_folder_and_from_bag(tmp_path, capsys):
    for i, src in enumerate((SAMPLE, SAMPLE / "bag")):
        out = tmp_path / f"bag{i}.mp4"
        assert wmm(["render", str(src), "--out", str(out), "--end", "1.0", "--width", str(W), "--height", str(H)]) == 0
        printed = capsys.readouterr().out
        size, frames = _frames(out)
        assert size == (W, H) and len(frames) == 21  # 0, 0.05, …, 1.0 s at the default 20 fps
        assert _moves(frames) > 20
        assert f"wrote {out}" in printed
        assert 1 <= sum(line.startswith("  rendered ") for line in printed.splitlines()) <= 10  # a few, not a bar
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag0.mp4", "bag1.mp4"]  # no temporary left


def test_a_gif_decodes(tmp_path):
    out = tmp_path / "clip.gif"
    assert wmm(["render", str(SAMPLE), "--out", str(out), "--start", "0.5", "--end", "1.5", "--fps", "10",
                "--width", str(W), "--height", str(H), "--no-progress"]) == 0
    assert out.read_bytes()[:6] in (b"GIF87a", b"GIF89a")
    size, frames = _frames(out)
    assert size == (W, H) and len(frames) == 11 and _moves(frames) > 20


def _refused(capsys, args: list[str], folder: Path, says: str) -> None:
    before = sorted(folder.rglob("*"))
    assert wmm(["render", *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("wmm render: error:") and says in err, err
    assert sorted(folder.rglob("*")) == before  # nothing written, no temporary left


def test_bad_input_is_one_line_exit_2_and_leaves_nothing(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    kept = tmp_path / "kept.mp4"
    kept.write_bytes(b"an older video")
    (tmp_path / "folder.mp4").mkdir()
    _refused(capsys, [str(tmp_path / "missing"), "--out", str(tmp_path / "a.mp4")], tmp_path, "no such")
    _refused(capsys, [str(empty), "--out", str(kept)], tmp_path, "neither a bag")
    _refused(capsys, [str(SAMPLE), "--out", str(tmp_path / "nowhere" / "a.mp4")], tmp_path, "does not exist")
    _refused(capsys, [str(SAMPLE), "--out", str(tmp_path / "folder.mp4")], tmp_path, "is a folder")
    _refused(capsys, [str(SAMPLE), "--out", str(tmp_path / "a.avi")], tmp_path, ".mp4 or .gif")
    _refused(capsys, [str(SAMPLE), "--out", str(kept), "--start", "5.0"], tmp_path, "--start")
    _refused(capsys, [str(SAMPLE), "--out", str(kept), "--width", "161"], tmp_path, "even")
    assert kept.read_bytes() == b"an older video"


def test_an_interrupted_render_leaves_the_old_file_and_no_temporary(tmp_path, capsys, monkeypatch):
    kept = tmp_path / "kept.mp4"
    kept.write_bytes(b"an older video")
    from wmm_control.render.video import VideoWriter

    real_write = VideoWriter.write

    def write(self, frame):
        if self.frames == 5:
            raise KeyboardInterrupt
        real_write(self, frame)

    monkeypatch.setattr(VideoWriter, "write", write)
    assert wmm(["render", str(SAMPLE), "--out", str(kept), "--end", "1.0", "--width", str(W), "--height", str(H),
                "--no-progress"]) == 130
    assert kept.read_bytes() == b"an older video"
    assert [p.name for p in tmp_path.iterdir()] == ["kept.mp4"]


@pytest.mark.skipif(ctypes.util.find_library("OSMesa") is not None, reason="OSMesa is installed: it would render")
def test_without_a_gl_backend_one_line_says_what_to_install(tmp_path):
    out = tmp_path / "a.mp4"
    env = {**os.environ, "MUJOCO_GL": "osmesa"}
    env.pop("PYOPENGL_PLATFORM", None)
    p = subprocess.run([sys.executable, "-m", "wmm_control.cli", "render", str(SAMPLE), "--out", str(out)],
                       capture_output=True, text=True, cwd=ROOT, env=env, timeout=120)
    assert p.returncode == 2, p.stderr
    assert p.stderr.count("\n") == 1 and "libosmesa6" in p.stderr and "MUJOCO_GL=egl" in p.stderr, p.stderr
    assert list(tmp_path.iterdir()) == []

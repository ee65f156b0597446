"""`wmm render BAG|RUN --out FILE.mp4|FILE.gif`: an offscreen MuJoCo video of a run — the robot, the reference
path (green), the end effector's trail (red), the platform's path (grey), and the sim time and the PPF margin in
the top-left corner (:mod:`wmm_control.render`).

BAG|RUN is what `wmm analyze` takes: a bag folder, a folder holding one as bag/ (`wmm demo`'s DIR,
bags/sample_paper_fig5_9_2s), or the DIR (or timeseries.npz) of a `wmm run`. A bag carries its parameters; a run's
scenario is the one its metrics.json names in config/, or ``--config FILE`` (a run made with ``--set`` overrides:
give the same file; the overrides are not recorded, only the robot file and the reference matter here).

Progress: a bar on stderr when it is a terminal, else a line on stdout per 10 % of the frames.

Exit codes: 0 = written; 2 = BAG|RUN cannot be read, an option is out of range, --out cannot be written (its
folder missing, a folder in its place, not .mp4/.gif), or no OpenGL backend (one line on stderr saying what to
install). The video is written into a temporary folder next to --out and moved into place when complete: on any
error nothing is left behind and a file already at --out stays as it was.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from wmm_control.outputs import OutputError, check_out_dir, staged
from wmm_control.progress import progress

__all__ = ["add_arguments", "main", "DEFAULT_FPS", "DEFAULT_WIDTH", "DEFAULT_HEIGHT"]

DEFAULT_FPS = 20.0
DEFAULT_WIDTH, DEFAULT_HEIGHT = 320, 240


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of `wmm render`."""
    p.add_argument("run", metavar="BAG|RUN", help="bag folder, a folder holding bag/ (`wmm demo --out`), or a "
                                                  "`wmm run` output folder / timeseries.npz")
    p.add_argument("--out", required=True, help="the video: FILE.mp4 (H.264) or FILE.gif; its folder must exist")
    p.add_argument("--config", help="scenario of a `wmm run` folder (default: the one its metrics.json names, in "
                                    "config/); a bag carries its own")
    p.add_argument("--fps", type=float, default=DEFAULT_FPS, help="frames per second of video (default: %(default)g)")
    p.add_argument("--speed", type=float, default=1.0,
                   help="sim seconds per second of video (default: %(default)g, real time)")
    p.add_argument("--width", type=int, default=DEFAULT_WIDTH, help="pixels (default: %(default)d)")
    p.add_argument("--height", type=int, default=DEFAULT_HEIGHT, help="pixels (default: %(default)d)")
    p.add_argument("--start", type=float, help="first sim time shown [s] (default: the run's start)")
    p.add_argument("--end", type=float, help="last sim time shown [s] (default: the run's end)")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress (default: a bar when stderr is a terminal, else a line per 10 %% of the frames)")


def check_out_file(path: str | Path) -> Path:
    """--out as a Path once it names a .mp4 or .gif file that can be created in an existing folder; OutputError
    otherwise. Creates nothing."""
    from wmm_control.render.video import FORMATS

    out = Path(path)
    if out.suffix.lower() not in FORMATS:
        raise OutputError(f"--out {out}: expected a file name ending in {' or '.join(FORMATS)}")
    if out.is_dir():
        raise OutputError(f"--out {out}: is a folder, expected a file name (e.g. {out / 'robot.mp4'})")
    parent = out.parent
    if not parent.is_dir():
        raise OutputError(f"--out {out}: the folder {parent} does not exist (create it first)")
    check_out_dir(parent, files=(out.name,), option="--out")
    return out


def _progress(total: int, enabled: bool | None):
    """A tqdm bar on stderr, a line per 10 % of the frames on stdout, or None (off)."""
    return progress(total, enabled, line=lambda done, n: f"  rendered {done} / {n} frames", unit="frame",
                    desc="render")


def _check_options(args: argparse.Namespace) -> None:
    from wmm_control.render.errors import RenderError

    for name in ("width", "height"):
        v = getattr(args, name)
        if not 16 <= v <= 4096:
            raise RenderError(f"--{name} {v}: expected 16 … 4096 pixels")
    if not 0 < args.fps <= 120:
        raise RenderError(f"--fps {args.fps:g}: expected > 0 and ≤ 120")
    if not 0 < args.speed <= 1000:
        raise RenderError(f"--speed {args.speed:g}: expected > 0 and ≤ 1000")
    if args.out.lower().endswith(".mp4") and (args.width % 2 or args.height % 2):
        raise RenderError(f"--width {args.width} --height {args.height}: an MP4 (H.264, yuv420p) needs even sizes")


def main(args: argparse.Namespace) -> int:
    """Render; print where the video went and how long it took."""
    from wmm_control.render.scene import import_mujoco

    import_mujoco()  # MUJOCO_GL set (egl unless the user chose) before anything imports mujoco, which reads it then
    from wmm_control.bag.analysis import load_run
    from wmm_control.bag.errors import BagError
    from wmm_control.model.loaded import load_robot
    from wmm_control.render import make_clip, render_clip

    _check_options(args)
    out = check_out_file(args.out)
    src = Path(args.run)
    if not (src.exists() or src.is_symlink()):
        raise BagError(f"{src}: no such bag or run folder")
    run = load_run(src, config=args.config)
    clip = make_clip(run, fps=args.fps, speed=args.speed, start=args.start, end=args.end)
    robot = load_robot(run.scenario.sim["model.description"], share=run.robot)  # loaded by load_run already
    bar = _progress(len(clip), args.progress)
    try:
        with staged(out.parent) as tmp:
            done = render_clip(clip, tmp / out.name, robot=robot, width=args.width, height=args.height,
                               progress=bar.update if bar is not None else None)
    finally:
        if bar is not None:
            bar.close()
    size = out.stat().st_size
    print(f"wrote {out} ({done['frames']} frames, {args.width}×{args.height} at {args.fps:g} fps: "
          f"{clip.times[0]:.2f} … {clip.times[-1]:.2f} s of {run.name}; {size / 1e6:.2f} MB) in "
          f"{done['render_s']:.1f} s ({1e3 * done['render_s'] / max(1, done['frames']):.0f} ms a frame)")
    return 0

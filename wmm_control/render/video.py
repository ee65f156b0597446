"""A :class:`~wmm_control.render.frames.Clip` → an MP4 (H.264, yuv420p) or a GIF, through the ffmpeg binary that
imageio-ffmpeg ships.

- MP4: :func:`imageio_ffmpeg.write_frames` (libx264, yuv420p, ``+faststart``: plays in browsers and players);
- GIF: ffmpeg's two-pass palette (``palettegen`` over the whole clip, ``stats_mode=diff``: the colours of what
  moves; then ``paletteuse`` with a Bayer dither), looping.

What a frame shows: the robot at the frame's q; the reference path of P_R (green) at the end effector's
height; the end effector's trail from the clip's start (red) and the platform's P_o path on the floor (grey);
top-left, the sim time and the PPF margin of the frame's row with the least margin so far
(:mod:`wmm_control.render.frames`).
"""

from __future__ import annotations

import subprocess
from collections.abc import Callable
from pathlib import Path

import numpy as np

from wmm_control.errors import one_line
from wmm_control.render.errors import RenderError
from wmm_control.render.frames import Clip
from wmm_control.render.overlay import TextOverlay
from wmm_control.render.scene import Polyline, SceneRenderer

__all__ = ["VideoWriter", "render_clip", "FORMATS", "REFERENCE_RGBA", "TRAIL_RGBA", "PLATFORM_RGBA"]

FORMATS = (".mp4", ".gif")
REFERENCE_RGBA = (0.05, 0.8, 0.2, 1.0)
TRAIL_RGBA = (0.9, 0.1, 0.1, 1.0)
PLATFORM_RGBA = (0.35, 0.35, 0.45, 1.0)
MIN_STEP_PX = 1.0  # a trail gets a new segment once its point moved this far in the picture


class VideoWriter:
    """Frames ((height, width, 3) uint8 RGB) → ``path`` (.mp4 or .gif) at ``fps``; :meth:`close` finishes the file
    (RenderError when ffmpeg failed). A context manager; on an exception the encoder is stopped and the (partial)
    file is left for the caller to remove."""

    def __init__(self, path: str | Path, *, width: int, height: int, fps: float) -> None:
        import imageio_ffmpeg

        self.path, self.size, self.frames = Path(path), (int(width), int(height)), 0
        kind = self.path.suffix.lower()
        if kind not in FORMATS:
            raise RenderError(f"{path}: expected a file name ending in {' or '.join(FORMATS)}, got {kind or 'none'}")
        if kind == ".mp4":
            if width % 2 or height % 2:
                raise RenderError(f"--width/--height {width}×{height}: H.264 (yuv420p) needs even numbers")
            self._gen = imageio_ffmpeg.write_frames(str(self.path), self.size, fps=float(fps), codec="libx264",
                                                    pix_fmt_out="yuv420p", quality=7, macro_block_size=2,
                                                    ffmpeg_log_level="error", output_params=["-movflags", "+faststart"])
            self._gen.send(None)
            self._proc = None
        else:
            graph = ("split[a][b];[a]palettegen=stats_mode=diff:max_colors=128[p];"
                     "[b][p]paletteuse=dither=bayer:bayer_scale=4:diff_mode=rectangle")
            cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
                   "-s", f"{width}x{height}", "-r", f"{float(fps):g}", "-i", "-", "-filter_complex", graph,
                   "-loop", "0", "-f", "gif", str(self.path)]
            self._gen = None
            self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                          stderr=subprocess.PIPE)

    def write(self, frame: np.ndarray) -> None:
        """Append one frame."""
        frame = np.ascontiguousarray(frame, dtype=np.uint8)
        if frame.shape != (self.size[1], self.size[0], 3):
            raise RenderError(f"frame of shape {frame.shape}, expected {(self.size[1], self.size[0], 3)}")
        try:
            if self._gen is not None:
                self._gen.send(frame)
            else:
                self._proc.stdin.write(frame.tobytes())
        except (OSError, RuntimeError) as err:
            raise RenderError(f"{self.path}: ffmpeg stopped taking frames ({err})") from err
        self.frames += 1

    def close(self) -> None:
        """Finish the file."""
        if self._gen is not None:
            gen, self._gen = self._gen, None
            try:
                gen.close()
            except (OSError, RuntimeError) as err:
                raise RenderError(f"{self.path}: ffmpeg failed ({one_line(err)[:200]})") from err
        elif self._proc is not None:
            proc, self._proc = self._proc, None
            proc.stdin.close()
            err = proc.stderr.read().decode(errors="replace")
            if proc.wait() != 0:
                raise RenderError(f"{self.path}: ffmpeg failed (exit {proc.returncode}: "
                                  f"{' '.join(err.split())[:200] or 'no message'})")

    def abort(self) -> None:
        """Stop the encoder without finishing the file."""
        if self._proc is not None:
            self._proc.kill()
            self._proc.wait()
            self._proc = None
        if self._gen is not None:
            gen, self._gen = self._gen, None
            try:
                gen.close()
            except Exception:  # the caller is already handling the error that brought us here
                pass

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def _clean(q: np.ndarray) -> np.ndarray:
    """q with each non-finite row replaced by the last finite one before it (zeros before the first)."""
    q = np.array(q, dtype=float)
    for k in np.flatnonzero(~np.all(np.isfinite(q), axis=1)):
        q[k] = q[k - 1] if k else 0.0
    return q


def render_clip(clip: Clip, path: str | Path, *, robot, width: int, height: int,
                progress: Callable[[int], None] | None = None) -> dict:
    """Render ``clip`` of ``robot`` (its LoadedRobot; a RobotDescription: its file loaded now) into ``path``
    (.mp4 or .gif);
    ``progress(n)`` is called with the frames done since the last call. Returns what was done: frames, width,
    height, fps, render_s (wall time of rendering and encoding) and the view."""
    import time

    wall0 = time.perf_counter()
    q = _clean(clip.run.ts["q"][clip.rows])
    with SceneRenderer(robot, width=width, height=height) as scene:
        ee, lo, hi = [], [], []
        for qk in q:  # pass 1, kinematics only: the trail, and what the camera must frame
            ee.append(scene.pose(qk))
            box = scene.extent()
            lo.append(box[0])
            hi.append(box[1])
        z_ref = float(ee[0][2])
        ref = np.column_stack([clip.reference, np.full(len(clip.reference), z_ref)])
        base = np.column_stack([q[:, :2], np.full(len(q), 0.002)])
        view = scene.frame(np.concatenate([ref, np.array(lo), np.array(hi)]))
        text = TextOverlay(height)
        digits = len(f"{clip.times[-1]:.2f}")  # the time's width: the stamp keeps its place
        line_px = max(2.0, height / 80)
        scene.keep(Polyline(ref, REFERENCE_RGBA, line_px))
        trails = [(base, PLATFORM_RGBA, 0.6 * line_px), (np.array(ee), TRAIL_RGBA, line_px)]
        px = [view.pixels(p, width, height) for p, _, _ in trails]
        last = [0] * len(trails)  # each trail's newest kept point
        with VideoWriter(path, width=width, height=height, fps=clip.fps) as out:
            for i, qk in enumerate(q):
                scene.pose(qk)
                for j, (pts, rgba, w) in enumerate(trails):
                    if np.hypot(*(px[j][i] - px[j][last[j]])) >= MIN_STEP_PX or i == len(q) - 1:
                        scene.keep(Polyline(pts[[last[j], i]], rgba, w))
                        last[j] = i
                img = scene.render()
                text.draw(img, [f"t = {clip.times[i]:{digits}.2f} s",
                                f"PPF margin {clip.margin[i]:5.3f} (min {clip.margin_min[i]:5.3f})"])
                out.write(img)
                if progress is not None:
                    progress(1)
    return {"frames": len(q), "width": width, "height": height, "fps": clip.fps,
            "render_s": time.perf_counter() - wall0, "view": view}

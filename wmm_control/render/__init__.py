"""`wmm render`: an offscreen MuJoCo video of a run or a bag — the robot, the reference path, the end effector's
trail, the sim time and the PPF margin.

- :mod:`~wmm_control.render.frames`: a run (:func:`wmm_control.bag.analysis.load_run`) → the clip's frames, the
  margin per frame, the reference path;
- :mod:`~wmm_control.render.scene`: the robot file's MuJoCo model rendered offscreen with the paths, a fixed
  camera framing them;
- :mod:`~wmm_control.render.overlay`: text in a corner;
- :mod:`~wmm_control.render.video`: the frames → MP4 / GIF through imageio-ffmpeg's ffmpeg.

Importing this package does not import mujoco (the scene does, once :func:`~wmm_control.render.scene.gl_backend`
has set ``MUJOCO_GL``).
"""

from wmm_control.render.errors import RenderError
from wmm_control.render.frames import Clip, make_clip
from wmm_control.render.video import FORMATS, VideoWriter, render_clip

__all__ = ["RenderError", "Clip", "make_clip", "render_clip", "VideoWriter", "FORMATS"]

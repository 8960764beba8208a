"""The options of ``blendctl render`` and their checks; light (no numpy, mujoco or Pillow), so
the CLI imports it to show the defaults. The rendering is :mod:`blendctl.experiments.render`."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from blendctl.errors import BlendctlError

__all__ = ["FORMATS", "RenderError", "VideoOptions", "check_video_path"]

FORMATS = (".gif", ".mp4")
"""Video formats by file suffix: GIF through Pillow, MP4 (H.264) through imageio-ffmpeg."""


class RenderError(BlendctlError):
    """A run log cannot be rendered: no OpenGL, a bad option, or a video that cannot be written."""


def check_video_path(path: Path) -> str:
    """The format of ``path`` by its suffix, one of :data:`FORMATS`.

    Raises:
        RenderError: The suffix is not ``.gif`` or ``.mp4``.
    """
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        got = repr(suffix) if suffix else "no suffix"
        raise RenderError(f"--out {path}: the video must end in {' or '.join(FORMATS)}, got {got}")
    return suffix


@dataclass(frozen=True)
class VideoOptions:
    """How a run log becomes a video: its timing, its size and the camera."""

    fps: int = 15
    """Frames per second of video [1/s], 1-60."""
    width_px: int = 480
    """Frame width [px], 16-3840 (even for MP4)."""
    height_px: int = 360
    """Frame height [px], 16-3840 (even for MP4)."""
    speed: float = 1.0
    """Simulated seconds per second of video [-], > 0 (2: twice as fast)."""
    max_seconds: float | None = None
    """Longest video [s], > 0 (None: the whole run)."""
    distance_m: float = 0.5
    """Distance of the camera from the tool tip [m], > 0: the tool, the fixture and the arm's
    lower links in view."""

    def check(self, suffix: str) -> None:
        """Refuse options out of range for a video of format ``suffix``, naming the CLI option.

        Raises:
            RenderError: An option is out of its range.
        """
        if not 1 <= self.fps <= 60:
            raise RenderError(f"--fps must be 1-60 frames per second, got {self.fps}")
        for name, value in (("--width", self.width_px), ("--height", self.height_px)):
            if not 16 <= value <= 3840:
                raise RenderError(f"{name} must be 16-3840 px, got {value}")
            if suffix == ".mp4" and value % 2:
                raise RenderError(f"{name} must be even for an MP4 (H.264 in yuv420p), got {value}")
        if not (math.isfinite(self.speed) and self.speed > 0.0):
            raise RenderError(
                f"--speed must be a positive number of simulated seconds per second, got {self.speed}"
            )
        if self.max_seconds is not None and not (math.isfinite(self.max_seconds) and self.max_seconds > 0.0):
            raise RenderError(f"--max-seconds must be a positive number of seconds, got {self.max_seconds}")
        if not (math.isfinite(self.distance_m) and self.distance_m > 0.0):
            raise RenderError(f"--distance must be a positive number of metres, got {self.distance_m}")

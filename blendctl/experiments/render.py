"""A run log replayed in MuJoCo offscreen, as a GIF or an MP4: ``blendctl render``.

Nothing is simulated again: each frame poses the run's world at one logged step and draws it.

* **The arm** at ``/step``'s ``q``: the *measured* joint angles (they carry the encoder noise of
  ``simulation.noise.joint_position_rad``; the true angles are not logged).
* **The tool** on the flange as the run built it: the recipe's tool with the metadata's
  ``tool_error`` (its true length and load). The USB plug and the screwdriver's bit are tools,
  so they move with the arm.
* **The fixture** at its true pose: ``/tf``'s ``fixture_true`` frame (50 Hz; it moves when a
  disturbance shifts it), or the metadata's ``fixture_pose_true`` for a log without ``/tf``.
  The fixtures' own moving parts are not logged and are drawn as built: the USB socket's spring
  tabs at their stops, the screw at its start (not turned, not driven in).
* **The text**: process, position, method and seed; simulated time; the current BO
  (``active_bo``, with "-> next" while a blend runs; "hold" in the post-roll) and every BO's blend
  weight w_BO of (16)-(19) as a bar; the outcome on the last frames.

The world is compiled by :func:`~blendctl.sim.scene.build_world` from what the metadata records
(``recipe_yaml``, ``fixture_pose_true``, ``tool_error``, ``friction``, ``retention_scale``): the
run's URDF text and compile, so the kinematics are the run's. It draws the Panda's collision
meshes: its visual meshes are COLLADA (``.dae``), which MuJoCo does not load, and the run's model
keeps no link geoms at all (``discardvisual`` drops non-colliding geoms): the world is compiled
``drawable`` for this, the same links, joints and inertials. A free camera looks at the tool tip
from :data:`CAMERA_AZIMUTH_DEG` and :data:`CAMERA_ELEVATION_DEG`, ``distance_m`` away, and follows
it.

MuJoCo takes its OpenGL backend from ``MUJOCO_GL`` when it is first imported, so
:func:`select_gl` chooses one before that: the user's ``MUJOCO_GL`` if set, else the first of
:data:`GL_BACKENDS` that renders in a fresh interpreter. Hence this module imports mujoco (and
the modules that do) inside its functions only, after :func:`select_gl`.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from blendctl.errors import LogError
from blendctl.experiments.render_options import RenderError, VideoOptions, check_video_path
from blendctl.runlog import RunLog, read_run
from blendctl.timeline import run_recipe

if TYPE_CHECKING:
    import mujoco

    from blendctl.sim.scene import World

__all__ = [
    "GL_BACKENDS",
    "RenderResult",
    "Replay",
    "frame_times_s",
    "render_run",
    "select_gl",
    "tip_camera",
]

CAMERA_AZIMUTH_DEG = 135.0
"""Azimuth of the camera about base z [deg]: in front of the arm and to its left."""
CAMERA_ELEVATION_DEG = -28.0
"""Elevation of the camera's view [deg] (negative: looking down)."""
GL_BACKENDS = ("egl", "osmesa")
"""Headless OpenGL backends of MuJoCo tried in turn when ``MUJOCO_GL`` is not set."""
GL_PROBE_TIMEOUT_S = 60.0
"""Longest a backend's probe may take [s]."""
FONT_FRACTION = 1 / 24
"""Text height as a fraction of the frame height [-]."""
OUTCOME_HOLD_S = 1.0
"""The outcome is written on the frames of the run's last second of simulated time [s]."""
ROBOT_RGBA = (0.86, 0.86, 0.84, 1.0)
"""Colour of the arm's links (MuJoCo's URDF import leaves them grey)."""
TABLE_RGBA = (0.55, 0.52, 0.48, 1.0)
"""Colour of the table top."""
HEADLIGHT_AMBIENT = 0.35
"""Ambient light of the camera's headlight [-] (MuJoCo's default 0.1 leaves the arm's far side black)."""
HEADLIGHT_DIFFUSE = 0.6
"""Diffuse light of the headlight [-] (default 0.4)."""
_PROBE = (
    "import mujoco\n"
    "r = mujoco.Renderer(mujoco.MjModel.from_xml_string('<mujoco/>'), 8, 8)\n"
    "r.render()\n"
    "r.close()\n"
)
"""What a backend must run in a fresh interpreter to be chosen: one frame rendered."""
_BO_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#bcbd22", "#17becf")
"""Bar colours of the BOs, in order (those of ``blendctl plot``'s weight panel)."""

Progress = Callable[[int, int], None]
"""Called after each frame with (frames done, frames in all)."""


@dataclass(frozen=True)
class RenderResult:
    """What :func:`render_run` wrote."""

    path: Path
    """The video file."""
    frames: int
    """Frames written [-]."""
    width_px: int
    height_px: int
    fps: int
    """Frames per second of video [1/s]."""
    gl_backend: str
    """The OpenGL backend MuJoCo rendered with (``MUJOCO_GL``)."""
    fixture_from_tf: bool
    """Whether the fixture's pose came from ``/tf`` (else the metadata's, fixed)."""


def select_gl() -> str:
    """Choose MuJoCo's OpenGL backend for this process, before mujoco is imported; its name.

    The user's ``MUJOCO_GL`` is kept as it is. Else each of :data:`GL_BACKENDS` renders one
    frame in a fresh interpreter and the first that does is set as ``MUJOCO_GL`` here. Where
    mujoco is imported already without ``MUJOCO_GL``, nothing can be chosen: it renders with
    what it took (GLFW, which needs a display), and ``""`` is returned.

    Raises:
        RenderError: No backend renders (each one's error is named).
    """
    chosen = os.environ.get("MUJOCO_GL", "")
    if chosen or "mujoco" in sys.modules:
        return chosen
    failures = []
    for backend in GL_BACKENDS:
        env = os.environ | {"MUJOCO_GL": backend}
        try:
            proc = subprocess.run(
                [sys.executable, "-c", _PROBE],
                env=env,
                capture_output=True,
                text=True,
                timeout=GL_PROBE_TIMEOUT_S,
                check=False,
            )
        except (OSError, subprocess.TimeoutExpired) as exc:
            failures.append(f"MUJOCO_GL={backend}: {exc}")
            continue
        if proc.returncode == 0:
            os.environ["MUJOCO_GL"] = backend
            return backend
        lines = [line for line in proc.stderr.strip().splitlines() if line.strip()]
        failures.append(f"MUJOCO_GL={backend}: {lines[-1] if lines else f'exit {proc.returncode}'}")
    raise RenderError(
        "no headless OpenGL for MuJoCo to render with ("
        + "; ".join(failures)
        + "); install Mesa's EGL (Debian/Ubuntu: apt-get install libegl1) or OSMesa (libosmesa6), "
        "or set MUJOCO_GL to a backend that works on this machine"
    )


def frame_times_s(
    t_start_s: float, t_end_s: float, fps: int, speed: float, max_seconds: float | None = None
) -> np.ndarray:
    """Simulated time of each frame [s]: one every ``speed / fps`` of simulated time from
    ``t_start_s`` to ``t_end_s``, or to ``max_seconds`` of video; at least one frame.

    Args:
        t_start_s, t_end_s: The first and last logged step [s].
        fps: Frames per second of video [1/s].
        speed: Simulated seconds per second of video [-].
        max_seconds: Longest video [s] (None: the whole run).
    """
    span_s = max(0.0, t_end_s - t_start_s)
    if max_seconds is not None:
        span_s = min(span_s, max_seconds * speed)
    n = math.floor(span_s * fps / speed + 1e-9) + 1
    return t_start_s + np.arange(n) * (speed / fps)


def _meta_json(run: RunLog, key: str) -> Any:
    """The metadata's JSON entry ``key``, as a :class:`LogError` naming it if absent or bad."""
    import json

    text = run.metadata.get(key)
    if text is None:
        raise LogError(f"{run.path}: no {key} in the metadata (the world cannot be rebuilt without it)")
    try:
        return json.loads(text)
    except ValueError as exc:
        raise LogError(f"{run.path}: metadata {key} is not JSON ({exc})") from None


def _meta_float(run: RunLog, key: str) -> float:
    """The metadata's number ``key``, as a :class:`LogError` naming it if absent or bad."""
    text = run.metadata.get(key)
    try:
        value = float(text) if text is not None else math.nan
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise LogError(f"{run.path}: metadata {key} must be a finite number, got {text!r}")
    return value


class Replay:
    """A run's world, rebuilt from its log, posed at its logged steps.

    Args:
        run: The loaded run log.

    Raises:
        LogError: The log lacks what the world is built from (the recipe, the true fixture
            pose, the tool error, friction, retention), or the ``q`` field.
        ModelError: The fixture cannot be built at the logged pose.
    """

    def __init__(self, run: RunLog) -> None:
        import mujoco

        from blendctl.sim.fixtures.base import FixturePose
        from blendctl.sim.scene import TOOL_GROUP, build_world
        from blendctl.sim.tools import ToolError

        if "q" not in run.fields or run.fields["q"].shape[1] != 7:
            raise LogError(f"{run.path}: no 7-joint 'q' field in /step, the arm cannot be posed")
        if run.n_steps == 0:
            raise LogError(f"{run.path}: no steps to render")
        self.run = run
        recipe = run_recipe(run)
        pose = _meta_json(run, "fixture_pose_true")
        err = _meta_json(run, "tool_error")
        try:
            true_pose = FixturePose(
                tuple(float(v) for v in pose["position_m"]),  # type: ignore[arg-type]
                float(pose["yaw_rad"]),
                tuple(float(v) for v in pose["tilt_rad"]),  # type: ignore[arg-type]
            )
            tool_error = ToolError(
                length_m=float(err["length_m"]),
                mass_kg=float(err["mass_kg"]),
                com_m=tuple(float(v) for v in err["com_m"]),  # type: ignore[arg-type]
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise LogError(
                f"{run.path}: metadata fixture_pose_true or tool_error is malformed ({exc})"
            ) from None
        self.world: World = build_world(
            recipe.tool,
            recipe.fixture,
            true_pose,
            _meta_float(run, "friction"),
            recipe.simulation.dt_s,
            tool_error,
            _meta_float(run, "retention_scale"),
            drawable=True,
        )
        model = self.world.model
        self.model: mujoco.MjModel = model
        self.data: mujoco.MjData = self.world.data
        for g in range(model.ngeom):  # colours only: a drawing aid
            if model.geom_bodyid[g] != 0 and model.geom_group[g] == 0:  # the arm's links
                model.geom_rgba[g] = ROBOT_RGBA
        model.vis.headlight.ambient[:] = HEADLIGHT_AMBIENT
        model.vis.headlight.diffuse[:] = HEADLIGHT_DIFFUSE
        table = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "table")
        if table >= 0:
            model.geom_rgba[table] = TABLE_RGBA
        self.tool_geom_ids = frozenset(int(g) for g in np.flatnonzero(model.geom_group == TOOL_GROUP))
        """The tool's geoms (what the segmentation of its pixels names)."""
        self._fixture_body = model.body(self.world.fixture.frame_body).id
        if int(model.body_parentid[self._fixture_body]) != 0:
            raise LogError(
                f"{run.path}: the fixture frame hangs below another body; its /tf pose cannot be set"
            )
        track = _fixture_track(run)
        self.fixture_from_tf = track is not None
        """Whether the fixture's pose per frame comes from ``/tf`` (else fixed, from the metadata)."""
        if track is None:
            track = (
                np.zeros(1),
                model.body_pos[self._fixture_body][None].copy(),
                model.body_quat[self._fixture_body][None].copy(),
            )
        self._track_t_s: np.ndarray = track[0]
        """Times of the fixture's poses (N,) [s]."""
        self._track_pos_m: np.ndarray = track[1]
        """Positions of the fixture frame (N, 3) [m]."""
        self._track_quat_wxyz: np.ndarray = track[2]
        """Orientations of the fixture frame (N, 4), w first."""
        self._q = run.fields["q"].astype(np.float64)

    def step_at(self, t_s: float) -> int:
        """Index of the last logged step at or before ``t_s`` [s] (the first step before it)."""
        return max(0, int(np.searchsorted(self.run.t_s, t_s, side="right")) - 1)

    def pose(self, i: int) -> None:
        """Pose the world at step ``i``: the logged q, the fixture's pose at its time; forward
        kinematics (``mj_forward``)."""
        import mujoco

        model, data = self.model, self.data
        data.qpos[:7] = self._q[i]
        k = max(0, int(np.searchsorted(self._track_t_s, self.run.t_s[i], side="right")) - 1)
        model.body_pos[self._fixture_body] = self._track_pos_m[k]
        model.body_quat[self._fixture_body] = self._track_quat_wxyz[k]
        mujoco.mj_forward(model, data)

    @property
    def tip_position_m(self) -> np.ndarray:
        """The tool tip in the base frame at the posed step (3,) [m]."""
        return self.data.xpos[self.world.tip_body_id].copy()


def _fixture_track(run: RunLog) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """``/tf``'s ``fixture_true`` frame: (N,) log times [s], (N, 3) positions [m] and (N, 4)
    quaternions (w, x, y, z); None where the log has none (or ``/tf`` cannot be read: a
    truncated log)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from blendctl.foxglove import FIXTURE_TRUE_FRAME

    times: list[float] = []
    poses: list[list[float]] = []
    try:
        with open(run.path or "", "rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            for _, _, msg, decoded in reader.iter_decoded_messages(topics=["/tf"]):
                for tf in decoded.transforms:
                    if tf.child_frame_id == FIXTURE_TRUE_FRAME:
                        p, r = tf.transform.translation, tf.transform.rotation
                        times.append(msg.log_time / 1e9)
                        poses.append([p.x, p.y, p.z, r.w, r.x, r.y, r.z])
    except Exception:  # mcap, CDR or I/O errors of a damaged /tf: the metadata's pose instead
        return None
    if not times:
        return None
    values = np.asarray(poses, dtype=np.float64)
    return np.asarray(times), values[:, :3], values[:, 3:]


class _Overlay:
    """The text and bars written on each frame (Pillow ``ImageDraw``)."""

    def __init__(self, run: RunLog, width_px: int, height_px: int) -> None:
        meta = run.metadata
        self.title = (
            f"{meta.get('process', '?')} at {meta.get('position', '?')}, "
            f"{meta.get('method', '?')} switching, seed {meta.get('seed', '?')}"
            + (" (truncated log)" if run.truncated else "")
        )
        n_bos = run.fields["weights"].shape[1] if "weights" in run.fields else 0
        labels = [s for s in meta.get("bo_labels", "").split(",") if s]
        self.labels = labels if len(labels) == n_bos else [f"BO {i}" for i in range(n_bos)]
        out = run.outcome
        reason = "" if out is None or out.get("reason") in (None, "", out["kind"]) else f": {out['reason']}"
        self.outcome = None if out is None else f"{out['kind']}{reason}"
        self.t_end_s = float(run.t_s[-1])
        self.size = max(9, round(height_px * FONT_FRACTION))
        self.font = ImageFont.load_default(size=self.size)
        self.width_px, self.height_px = width_px, height_px

    def draw(self, image: Image.Image, t_s: float, active: int, weights: np.ndarray) -> Image.Image:
        """``image`` with the title, the time, the current BO and the weight bars written on it."""
        layer = Image.new("RGBA", image.size, (0, 0, 0, 0))
        pen = ImageDraw.Draw(layer)
        s, pad = self.size, max(3, self.size // 3)
        n = len(self.labels)
        current = self.labels[active] if 0 <= active < n else "hold"
        others = [i for i in range(n) if i != active and math.isfinite(float(weights[i]))]
        blending_into = max(others, key=lambda i: float(weights[i]), default=None)
        if blending_into is not None and float(weights[blending_into]) > 0.0 and 0 <= active < n:
            current += f" -> {self.labels[blending_into]}"  # a blend (14)-(19): active until it ends
        lines = [self.title, f"t = {t_s:6.2f} s   BO: {current}"]
        if self.outcome and t_s >= self.t_end_s - OUTCOME_HOLD_S:
            lines.append(self.outcome)
        box_h = pad + len(lines) * (s + pad)
        pen.rectangle((0, 0, self.width_px, box_h), fill=(0, 0, 0, 150))
        for j, line in enumerate(lines):
            pen.text((pad, pad + j * (s + pad)), line, font=self.font, fill=(255, 255, 255, 255))
        if n:
            label_w = max(int(pen.textlength(label, font=self.font)) for label in self.labels)
            bar_w = max(20, self.width_px // 5)
            row_h = s + pad
            top = self.height_px - pad - n * row_h
            right = pad + label_w + pad + bar_w + pad + int(pen.textlength("1.00", font=self.font)) + pad
            pen.rectangle((0, top - pad, right, self.height_px), fill=(0, 0, 0, 150))
            for i, label in enumerate(self.labels):
                y = top + i * row_h
                w = float(weights[i]) if math.isfinite(float(weights[i])) else 0.0
                colour = _BO_COLORS[i % len(_BO_COLORS)]
                weight = (255, 255, 255, 255) if i == active else (190, 190, 190, 255)
                pen.text((pad, y), label, font=self.font, fill=weight)
                x0 = pad + label_w + pad
                pen.rectangle((x0, y + 2, x0 + bar_w, y + s - 1), outline=(120, 120, 120, 255))
                if w > 0.0:
                    pen.rectangle((x0, y + 2, x0 + round(bar_w * min(w, 1.0)), y + s - 1), fill=colour)
                pen.text((x0 + bar_w + pad, y), f"{w:.2f}", font=self.font, fill=weight)
        return Image.alpha_composite(image.convert("RGBA"), layer).convert("RGB")


def _frames(
    replay: Replay,
    times_s: np.ndarray,
    width_px: int,
    height_px: int,
    distance_m: float,
    progress: Progress | None,
) -> Iterator[Image.Image]:
    """The video's frames, rendered and written on, one per time of ``times_s``."""
    import mujoco

    model = replay.model
    model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width_px)
    model.vis.global_.offheight = max(int(model.vis.global_.offheight), height_px)
    try:
        renderer = mujoco.Renderer(model, height_px, width_px)
    except Exception as exc:  # the backend's own error types (EGL, OSMesa, GLFW)
        backend = os.environ.get("MUJOCO_GL") or "unset: GLFW, which needs a display"
        raise RenderError(
            f"MuJoCo cannot render offscreen with MUJOCO_GL={backend} ({type(exc).__name__}: {exc}); "
            f"set MUJOCO_GL to one of {', '.join(GL_BACKENDS)} before Python starts"
        ) from None
    run = replay.run
    overlay = _Overlay(run, width_px, height_px)
    camera = tip_camera(distance_m)
    weights = run.fields.get("weights")
    active = run.fields.get("active_bo")
    try:
        for k, t in enumerate(times_s):
            i = replay.step_at(float(t))
            replay.pose(i)
            camera.lookat[:] = replay.tip_position_m
            renderer.update_scene(replay.data, camera=camera)
            image = Image.fromarray(renderer.render())
            current = int(active[i, 0]) if active is not None else -1
            w = weights[i] if weights is not None else np.zeros(0)
            yield overlay.draw(image, float(run.t_s[i]), current, w)
            if progress is not None:
                progress(k + 1, len(times_s))
    finally:
        renderer.close()


def tip_camera(distance_m: float) -> mujoco.MjvCamera:
    """The free camera of the video, ``distance_m`` [m] from its ``lookat`` (set it to the tip)."""
    import mujoco

    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.distance = distance_m
    camera.azimuth = CAMERA_AZIMUTH_DEG
    camera.elevation = CAMERA_ELEVATION_DEG
    return camera


def _write_gif(frames: Iterator[Image.Image], path: Path, fps: int) -> int:
    """Write the frames as a looping GIF (one adaptive palette per frame); the frame count."""
    images = [
        frame.quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
        for frame in frames
    ]
    images[0].save(
        path,
        format="GIF",
        save_all=True,
        append_images=images[1:],
        duration=round(1000 / fps),
        loop=0,
        optimize=True,
    )
    return len(images)


def _write_mp4(frames: Iterator[Image.Image], path: Path, fps: int, width_px: int, height_px: int) -> int:
    """Write the frames as an H.264 MP4 (yuv420p, what browsers play); the frame count.

    Raises:
        RenderError: imageio-ffmpeg is not installed.
    """
    try:
        import imageio_ffmpeg
    except ImportError:
        raise RenderError(
            f"--out {path}: MP4 needs imageio-ffmpeg (pip install imageio-ffmpeg), or write a .gif"
        ) from None
    writer = imageio_ffmpeg.write_frames(
        str(path),
        (width_px, height_px),
        fps=fps,
        codec="libx264",
        pix_fmt_in="rgb24",
        pix_fmt_out="yuv420p",
        macro_block_size=2,
        output_params=["-f", "mp4"],
        ffmpeg_log_level="error",
    )
    writer.send(None)  # starts ffmpeg
    n = 0
    try:
        for frame in frames:
            writer.send(np.ascontiguousarray(np.asarray(frame, dtype=np.uint8)))
            n += 1
    finally:
        writer.close()
    return n


def render_run(
    log: Path, out: Path, options: VideoOptions | None = None, progress: Progress | None = None
) -> RenderResult:
    """Replay the run log ``log`` in MuJoCo offscreen and write it to the video ``out``.

    Args:
        log: An MCAP run log (a truncated one renders what is readable).
        out: The video: ``.gif`` or ``.mp4``; its parent folder is created, and it is written
            whole or not at all (a temporary file beside it, renamed at the end).
        options: Timing, size and camera (None: :class:`VideoOptions`' defaults).
        progress: Called after each frame with (frames done, frames in all).

    Raises:
        RenderError: A bad format or option, or no OpenGL for MuJoCo.
        LogError: The log cannot be read, or lacks what the world is rebuilt from.
        OSError: The video cannot be written.
    """
    opts = options or VideoOptions()
    out = Path(out)
    suffix = check_video_path(out)
    opts.check(suffix)
    run = read_run(Path(log), allow_truncated=True)
    if run.n_steps == 0:
        raise LogError(f"{log}: no steps to render")
    backend = select_gl()
    replay = Replay(run)
    times = frame_times_s(float(run.t_s[0]), float(run.t_s[-1]), opts.fps, opts.speed, opts.max_seconds)
    frames = _frames(replay, times, opts.width_px, opts.height_px, opts.distance_m, progress)
    out.parent.mkdir(parents=True, exist_ok=True)
    part = out.with_name(f".{out.name}.part")
    try:
        if suffix == ".gif":
            n = _write_gif(frames, part, opts.fps)
        else:
            n = _write_mp4(frames, part, opts.fps, opts.width_px, opts.height_px)
        part.replace(out)
    finally:
        part.unlink(missing_ok=True)
    return RenderResult(
        path=out,
        frames=n,
        width_px=opts.width_px,
        height_px=opts.height_px,
        fps=opts.fps,
        gl_backend=os.environ.get("MUJOCO_GL", backend),
        fixture_from_tf=replay.fixture_from_tf,
    )

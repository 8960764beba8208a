"""``blendctl render``: a touch log replayed in MuJoCo offscreen, to a GIF and an MP4.

MuJoCo takes its OpenGL backend when it is first imported, and pytest has imported it (without
``MUJOCO_GL``) long before these tests run; so whatever renders runs in a fresh interpreter, as
``blendctl render`` does: the CLI itself, or the probe script below.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from blendctl.cli import app
from blendctl.experiments.render import frame_times_s
from blendctl.recipe import Recipe
from blendctl.runlog import read_run

REPO = Path(__file__).resolve().parent.parent
SIZE = (160, 120)
"""Frame size of the test videos (width, height) [px]."""
FPS = 4
"""Frames per second of the test GIF [1/s]."""


def _fresh_python(*args: str, timeout_s: float = 120.0) -> subprocess.CompletedProcess[str]:
    """Run ``python *args`` in a fresh interpreter with this checkout first on the path and no
    ``MUJOCO_GL`` (``blendctl render`` chooses one)."""
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    return subprocess.run(
        [sys.executable, *args], env=env, capture_output=True, text=True, timeout=timeout_s, check=False
    )


pytestmark = pytest.mark.slow  # every test here runs whole trials (or trains)


@pytest.fixture(scope="module")
def touch_log(tmp_path_factory: pytest.TempPathFactory, touch_recipe: Recipe, touch_text: str) -> Path:
    """A touch run at A with the oracle (the shortest process), logged."""
    from blendctl.executor import run_trial

    path = tmp_path_factory.mktemp("render") / "touch-oracle.mcap"
    result = run_trial(touch_recipe, touch_text, "A", "oracle", 1, path)
    assert result.success, result.reason
    return path


_PROBE = """
import json, sys
from pathlib import Path
from blendctl.cli import app

log, out, W, H, FPS = sys.argv[1], Path(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
size = ["--width", str(W), "--height", str(H)]
app(["render", log, "--out", str(out / "touch.gif"), "--fps", FPS, *size], standalone_mode=False)
app(["render", log, "--out", str(out / "touch.mp4"), "--fps", "5", "--max-seconds", "0.4", *size],
    standalone_mode=False)

import mujoco  # imported by the render above, with the backend it chose
import numpy as np
from blendctl.experiments.render import Replay, tip_camera
from blendctl.experiments.render_options import VideoOptions
from blendctl.runlog import read_run

replay = Replay(read_run(log))
renderer = mujoco.Renderer(replay.model, H, W)
renderer.enable_segmentation_rendering()
frames = []
for t in (0.0, 1.0, 2.0, 3.0, 4.0, float(replay.run.t_s[-1])):
    i = replay.step_at(t)
    replay.pose(i)
    camera = tip_camera(VideoOptions().distance_m)
    camera.lookat[:] = replay.tip_position_m
    renderer.update_scene(replay.data, camera=camera)
    seg = renderer.render()
    eyes = renderer.scene.camera  # mono rendering draws with the mean of the two eyes
    tip = replay.data.xpos[replay.world.tip_body_id]
    axis = replay.data.xmat[replay.world.tip_body_id].reshape(3, 3)[:, 2]  # tool axis, towards the tip
    frames.append({
        "tip": tip.tolist(), "inside": (tip - 0.004 * axis).tolist(), "axis": axis.tolist(),
        "pqm_tip": replay.run.fields["pqm"][i, :3].tolist(),
        **{k: np.mean([np.asarray(getattr(e, k), dtype=float) for e in eyes], axis=0).tolist()
           for k in ("pos", "forward", "up", "frustum_near", "frustum_bottom", "frustum_top",
                     "frustum_center", "frustum_width")},
        "seg_id": seg[..., 0].tolist(), "seg_type": seg[..., 1].tolist(),
    })
length_error_m = json.loads(replay.run.metadata["tool_error"])["length_m"]
print(json.dumps({"tool": sorted(replay.tool_geom_ids), "length_error_m": length_error_m,
                  "geom": int(mujoco.mjtObj.mjOBJ_GEOM), "frames": frames}))
"""
"""Renders the log with the CLI command (a GIF, an MP4), then probes the camera and the
segmentation of a few steps; prints the probe as JSON on its last line."""


@pytest.fixture(scope="module")
def rendered(touch_log: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str, dict[str, Any]]:
    """(folder of touch.gif and touch.mp4, what the CLI printed, the probe) of one fresh interpreter."""
    folder = tmp_path_factory.mktemp("videos")
    width, height = SIZE
    proc = _fresh_python("-c", _PROBE, str(touch_log), str(folder), str(width), str(height), str(FPS))
    assert proc.returncode == 0, proc.stderr
    printed, _, last = proc.stdout.strip().rpartition("\n")
    return folder, printed, json.loads(last)


def _frames(gif: Path) -> list[np.ndarray]:
    with Image.open(gif) as im:
        frames = []
        for k in range(im.n_frames):
            im.seek(k)
            frames.append(np.asarray(im.convert("RGB"), dtype=np.int16))
    return frames


def _scene_change(a: np.ndarray, b: np.ndarray) -> float:
    """Mean absolute difference of two frames in their middle third of rows, where no text is [-]."""
    h = a.shape[0]
    return float(np.abs(a[h // 3 : 2 * h // 3] - b[h // 3 : 2 * h // 3]).mean())


def test_gif_frames_follow_the_arm(touch_log: Path, rendered: tuple[Path, str, dict[str, Any]]) -> None:
    """The command renders the log to a GIF of one frame per 1/fps s; the picture changes while the
    arm moves (move_to_pose, the first 3 s) and stands still in the post-roll hold."""
    folder, printed, _ = rendered
    gif = folder / "touch.gif"
    width, height = SIZE
    assert f"wrote {gif}" in printed
    run = read_run(touch_log)
    times = frame_times_s(float(run.t_s[0]), float(run.t_s[-1]), FPS, 1.0)
    frames = _frames(gif)
    assert len(frames) == len(times)
    assert frames[0].shape == (height, width, 3)
    moving = [_scene_change(frames[k], frames[k + 1]) for k in range(1, int(2.0 * FPS))]
    assert min(moving) > 2.0, moving  # after its first quarter second, every frame of the approach differs
    post_roll_s = float(run.outcome["duration_s"]) - float(  # type: ignore[index]
        next(ev["t_s"] for ev in run.events if ev["kind"] == "process_end")
    )
    still = int(post_roll_s * FPS) - 1
    assert still >= 1
    held = [_scene_change(frames[-k - 1], frames[-k - 2]) for k in range(still)]
    assert max(held) < 0.5, (held, moving)  # the hold: only the encoder noise moves the arm


def _pixel(cam: dict[str, Any], point: list[float], width: int, height: int) -> tuple[float, float]:
    """(column, row) [px] of ``point`` [m] through the OpenGL camera ``cam`` (MuJoCo's
    ``mjvGLCamera``, the mean of the two eyes: eye, forward, up and the frustum ``mjr_render``
    sets with glFrustum)."""
    pos, fwd, up = (np.asarray(cam[k], dtype=float) for k in ("pos", "forward", "up"))
    fwd, up = fwd / np.linalg.norm(fwd), up / np.linalg.norm(up)
    right = np.cross(fwd, up)
    d = np.asarray(point) - pos
    x, y, z = d @ right, d @ up, d @ fwd
    near, bottom, top, center, half = (
        float(cam[f"frustum_{k}"]) for k in ("near", "bottom", "top", "center", "width")
    )
    half = half or 0.5 * (width / height) * (top - bottom)
    x_ndc = (near * x / z - center) / half
    y_ndc = (near * y / z - 0.5 * (top + bottom)) / (0.5 * (top - bottom))
    return 0.5 * (x_ndc + 1.0) * width, 0.5 * (1.0 - y_ndc) * height


def test_tool_tip_drawn_where_the_camera_projects_it(rendered: tuple[Path, str, dict[str, Any]]) -> None:
    """At steps across the run: the replayed tip is where the run's controller had it (the logged
    PQM x of (7), pinocchio at the same measured q, with the nominal tool: the true tool is
    ``tool_error.length_m`` longer); it projects (with the camera's own eye and frustum) to the
    frame's centre; and the pixel of a point just inside the tool, 4 mm behind the tip, is drawn
    by a tool geom (MuJoCo's segmentation render)."""
    width, height = SIZE
    probe = rendered[2]
    tool, geom = set(probe["tool"]), probe["geom"]
    assert tool
    for frame in probe["frames"]:
        nominal_tip = np.asarray(frame["tip"]) - probe["length_error_m"] * np.asarray(frame["axis"])
        np.testing.assert_allclose(nominal_tip, frame["pqm_tip"], atol=1e-5)  # float32 in the log
        u, v = _pixel(frame, frame["tip"], width, height)
        assert abs(u - width / 2) < 1.0 and abs(v - height / 2) < 1.0, (u, v)  # the camera frames the tip
        u, v = _pixel(frame, frame["inside"], width, height)
        col, row = int(u), int(v)
        assert frame["seg_type"][row][col] == geom and frame["seg_id"][row][col] in tool, (col, row)
        seg = np.asarray(frame["seg_id"])
        kinds = np.asarray(frame["seg_type"])
        rows, cols = np.nonzero(np.isin(seg, list(tool)) & (kinds == geom))
        assert rows.size > 20  # the tool is drawn, not a stray pixel
        assert abs(float(np.median(cols)) - width / 2) < 0.15 * width  # around the tip, not elsewhere


def test_mp4(rendered: tuple[Path, str, dict[str, Any]]) -> None:
    """``--out X.mp4`` writes an H.264 MP4 (imageio-ffmpeg); ``--max-seconds`` cuts the video."""
    folder, printed, _ = rendered
    width, height = SIZE
    assert f"(3 frames, {width}x{height} at 5 fps" in printed
    head = (folder / "touch.mp4").read_bytes()[:12]
    assert head[4:8] == b"ftyp"  # an ISO media file
    assert sorted(p.name for p in folder.iterdir()) == ["touch.gif", "touch.mp4"]  # no temporary left


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["nosuch.mcap", "--out", "x.gif"], "run log not found"),
        (["LOG", "--out", "x.avi"], "must end in .gif or .mp4"),
        (["LOG", "--out", "x"], "must end in .gif or .mp4"),
        (["LOG", "--out", "x.mp4", "--width", "161"], "--width must be even"),
        (["LOG", "--out", "x.gif", "--speed", "0"], "--speed must be a positive"),
        (["LOG", "--out", "x.gif", "--fps", "0"], "--fps must be 1-60"),
    ],
)
def test_bad_input_exit_2(touch_log: Path, tmp_path: Path, args: list[str], message: str) -> None:
    """A missing log, a format other than GIF or MP4 and options out of range: exit 2, a message
    naming them, nothing written (all refused before any rendering)."""
    argv = [str(touch_log) if a == "LOG" else str(tmp_path / a) if a.startswith("x") else a for a in args]
    result = CliRunner().invoke(app, ["render", *argv])
    assert result.exit_code == 2, result.output
    assert "error:" in result.output and message in result.output.replace("\n", " ")
    assert not [p for p in tmp_path.iterdir()]


def test_not_a_run_log(tmp_path: Path) -> None:
    """A file that is not MCAP: exit 2 naming it."""
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not mcap")
    result = CliRunner().invoke(app, ["render", str(bad), "--out", str(tmp_path / "x.gif")])
    assert result.exit_code == 2
    assert "not an MCAP file" in result.output


def test_no_opengl_exit_2(touch_log: Path, tmp_path: Path) -> None:
    """Neither EGL nor OSMesa usable (PyOpenGL pinned to a platform that does not exist): exit 2
    naming both backends and what to install."""
    env_platform = {"PYOPENGL_PLATFORM": "none-such"}
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"} | env_platform
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    proc = subprocess.run(
        [sys.executable, "-m", "blendctl.cli", "render", str(touch_log), "--out", str(tmp_path / "x.gif")],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 2, proc.stderr
    assert "no headless OpenGL" in proc.stderr
    assert "MUJOCO_GL=egl" in proc.stderr and "MUJOCO_GL=osmesa" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "x.gif").exists()


def test_frame_times() -> None:
    """One frame per speed/fps s of simulated time from the first step, to the last or the cap."""
    np.testing.assert_allclose(frame_times_s(0.0, 1.0, 4, 1.0), [0.0, 0.25, 0.5, 0.75, 1.0])
    np.testing.assert_allclose(frame_times_s(0.5, 4.5, 2, 2.0), [0.5, 1.5, 2.5, 3.5, 4.5])
    np.testing.assert_allclose(frame_times_s(0.0, 10.0, 10, 1.0, max_seconds=0.3), [0.0, 0.1, 0.2, 0.3])
    np.testing.assert_allclose(frame_times_s(2.0, 2.0, 15, 1.0), [2.0])  # one step: one frame


def test_drawable_world_has_the_runs_kinematics() -> None:
    """The world compiled to be drawn has the arm's link meshes, which the run's world lacks, and
    puts every body and the tool tip where the run's world does (the same URDF links and joints)."""
    import mujoco

    from blendctl.sim.fixtures.base import FixturePose
    from blendctl.sim.scene import build_world
    from blendctl.trial import READY_Q

    pose = FixturePose((0.46, -0.15, 0.09), 0.3)
    run_world = build_world("usb_plug", "usb_socket", pose, 0.5, 1e-3)
    drawn = build_world("usb_plug", "usb_socket", pose, 0.5, 1e-3, drawable=True)
    arm_geoms = [
        int(np.sum((w.model.geom_group == 0) & (w.model.geom_bodyid > 0))) for w in (run_world, drawn)
    ]
    assert arm_geoms[0] == 0 and arm_geoms[1] >= 8  # link0-link7's collision meshes
    assert drawn.model.nbody == run_world.model.nbody and drawn.model.nq == run_world.model.nq
    q = np.asarray(READY_Q) + np.linspace(-0.3, 0.3, 7)
    for world in (run_world, drawn):
        world.data.qpos[:7] = q
        mujoco.mj_kinematics(world.model, world.data)
    np.testing.assert_array_equal(drawn.data.xpos, run_world.data.xpos)
    np.testing.assert_array_equal(drawn.data.xquat, run_world.data.xquat)

"""Reference generators of the nine BOs of Table I: pure functions of time and the BO's start.

Each returns the :class:`~blendctl.control.ufic.Reference` (x_d, x_dot_d, x_ddot_d, f_d) of
its BO at ``t_s`` seconds after the BO started. Poses are in the base frame; "down" is -z.
Smooth references are what keeps the 1 J energy tank of (25) from draining: positions follow
minimum-jerk profiles and forces ramp in with a smoothstep.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from blendctl import recipe as rc
from blendctl.control import kernels
from blendctl.control.poses import axis_angle_matrix, rotation_vector
from blendctl.control.ufic import Reference
from blendctl.state import F64

ZERO6 = np.zeros(6)  # shared; never mutated (numba kernels take writable arrays)
_APPROACH_RAMP_S = 0.2  # establish contact: time to reach the approach speed [s]


@dataclass(frozen=True)
class BOContext:
    """What a BO's reference depends on besides time: where it started and where the goal is."""

    start_position: F64
    """Tool-tip position when the BO started (3,) [m]."""
    start_rotation: F64
    """Tool-tip orientation when the BO started (3, 3)."""
    goal_position: F64
    """Believed execution position x_goal (3,) [m]."""
    goal_rotation: F64
    """Tool orientation of the execution position (3, 3)."""
    start_to_goal_rotvec: F64 = field(init=False)
    """Rotation vector of R_goal R_start^T [rad] (derived)."""

    def __post_init__(self) -> None:
        rotvec = rotation_vector(self.goal_rotation @ self.start_rotation.T)
        object.__setattr__(self, "start_to_goal_rotvec", rotvec)


def smoothstep(t_s: float, duration_s: float) -> float:
    """0 -> 1 over ``duration_s`` with zero slope at both ends (3 u^2 - 2 u^3)."""
    u = min(1.0, max(0.0, t_s / duration_s))
    return u * u * (3.0 - 2.0 * u)


def min_jerk(t_s: float, duration_s: float) -> tuple[float, float, float]:
    """Minimum-jerk phase s, s_dot [1/s], s_ddot [1/s^2] with s: 0 -> 1 over ``duration_s``."""
    if t_s >= duration_s:
        return 1.0, 0.0, 0.0
    u = max(0.0, t_s / duration_s)
    s = u**3 * (10.0 - 15.0 * u + 6.0 * u * u)
    ds = 30.0 * u * u * (1.0 - u) ** 2 / duration_s
    dds = 60.0 * u * (1.0 - 3.0 * u + 2.0 * u * u) / duration_s**2
    return s, ds, dds


def _down_force(force_n: float) -> F64:
    return np.array([0.0, 0.0, -force_n, 0.0, 0.0, 0.0])


def _hold(ctx: BOContext, position: F64, wrench: F64, rotation: F64 | None = None) -> Reference:
    return Reference(position, ctx.goal_rotation if rotation is None else rotation, ZERO6, ZERO6, wrench)


def move_to_pose(bo: rc.MoveToPose, t_s: float, ctx: BOContext) -> Reference:
    """BO1: minimum-jerk line from the start to goal + offset, orientation slerped to the goal's."""
    s, ds, dds = min_jerk(t_s, bo.duration_s)
    target = ctx.goal_position + np.asarray(bo.offset_m)
    pose = kernels.interpolated_pose(
        ctx.start_position,
        ctx.start_rotation,
        target - ctx.start_position,
        ctx.start_to_goal_rotvec,
        s,
        ds,
        dds,
    )
    return Reference(*pose, ZERO6)


def establish_contact(bo: rc.EstablishContact, t_s: float, ctx: BOContext) -> Reference:
    """BO2: the pose reference descends at ``approach_speed`` until ``max_travel`` below the start."""
    v, ramp_s = bo.approach_speed_m_s, _APPROACH_RAMP_S
    if t_s < ramp_s:  # accelerate linearly to the approach speed
        travel, speed = v * t_s * t_s / (2.0 * ramp_s), v * t_s / ramp_s
    else:
        travel, speed = v * (t_s - 0.5 * ramp_s), v
    if travel >= bo.max_travel_m:
        travel, speed = bo.max_travel_m, 0.0
    position = ctx.start_position - np.array([0.0, 0.0, travel])
    velocity = np.array([0.0, 0.0, -speed, 0.0, 0.0, 0.0])
    return Reference(position, ctx.goal_rotation, velocity, ZERO6, ZERO6)


def spiral_offset(t_s: float, pitch_m: float, speed_m_s: float, max_radius_m: float) -> F64:
    """Archimedean spiral r = b theta (b = pitch / 2 pi) travelled at about ``speed`` (3,) [m].

    Arc length of r = b theta is about b theta^2 / 2, so theta(t) = sqrt(2 v t / b); beyond
    ``max_radius`` the reference keeps circling at that radius.
    """
    b = pitch_m / (2.0 * math.pi)
    theta = math.sqrt(2.0 * speed_m_s * max(t_s, 0.0) / b)
    r = b * theta
    if r > max_radius_m:
        t_edge = (max_radius_m / b) ** 2 * b / (2.0 * speed_m_s)
        theta = max_radius_m / b + speed_m_s * (t_s - t_edge) / max_radius_m
        r = max_radius_m
    return np.array([r * math.cos(theta), r * math.sin(theta), 0.0])


def _spiral(bo: rc.FindHole | rc.FindSocket, t_s: float, ctx: BOContext) -> Reference:
    """BO3/BO4: spiral search in xy around the start while pressing down with f_d."""
    offset = spiral_offset(t_s, bo.pitch_m, bo.speed_m_s, bo.max_radius_m)
    wrench = _down_force(bo.force_n * smoothstep(t_s, bo.force_ramp_s))
    return _hold(ctx, ctx.start_position + offset, wrench)


def find_screw(bo: rc.FindScrew, t_s: float, ctx: BOContext) -> Reference:
    """BO5: press on the screw head; compliant xy lets the bit settle into the recess."""
    return _hold(ctx, ctx.start_position, _down_force(bo.force_n * smoothstep(t_s, bo.force_ramp_s)))


def wiggle_rotation(ctx: BOContext, amplitude_rad: float, frequency_hz: float, t_s: float) -> F64:
    """Goal orientation tilted by a circular wiggle about base x and y, amplitude ramped in over 0.5 s."""
    a = amplitude_rad * smoothstep(t_s, 0.5)
    w = 2.0 * math.pi * frequency_hz * t_s
    return kernels.mat_mat(
        axis_angle_matrix(np.array([a * math.sin(w), a * math.cos(w) - a, 0.0])), ctx.goal_rotation
    )


def _push_in(bo: rc.Insert | rc.Plug, t_s: float, ctx: BOContext) -> Reference:
    """BO6/BO8: push down with f_d while wiggling; x_d is the start xy at ``depth`` below the goal."""
    position = np.array([ctx.start_position[0], ctx.start_position[1], ctx.goal_position[2] - bo.depth_m])
    wrench = _down_force(bo.force_n * smoothstep(t_s, bo.force_ramp_s))
    rotation = wiggle_rotation(ctx, bo.wiggle.amplitude_rad, bo.wiggle.frequency_hz, t_s)
    return _hold(ctx, position, wrench, rotation)


def screw(bo: rc.Screw, t_s: float, ctx: BOContext) -> Reference:
    """BO7: constant downward force on the push-to-trigger driver."""
    return _hold(ctx, ctx.start_position, _down_force(bo.force_n * smoothstep(t_s, bo.force_ramp_s)))


def unplug(bo: rc.Unplug, t_s: float, ctx: BOContext) -> Reference:
    """BO9: intermittent pull along +z: a smooth pulse of ``pull_force`` for ``duty`` of each period."""
    phase = (t_s % bo.period_s) / bo.period_s
    pulse = math.sin(math.pi * phase / bo.duty) ** 2 if phase < bo.duty else 0.0
    return _hold(ctx, ctx.start_position, _down_force(-bo.pull_force_n * pulse))


_GENERATORS: dict[type, Callable[[Any, float, BOContext], Reference]] = {
    rc.MoveToPose: move_to_pose,
    rc.EstablishContact: establish_contact,
    rc.FindSocket: _spiral,
    rc.FindHole: _spiral,
    rc.FindScrew: find_screw,
    rc.Insert: _push_in,
    rc.Plug: _push_in,
    rc.Screw: screw,
    rc.Unplug: unplug,
}


def reference(bo: rc.BO, t_s: float, ctx: BOContext) -> Reference:
    """Reference of any BO (dispatch on the recipe model's type)."""
    return _GENERATORS[type(bo)](bo, t_s, ctx)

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
from blendctl.control.poses import rotation_vector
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
    retreat_m: float = 0.0
    """Move-to-pose only: rise this far straight up before the line (a recovery's retreat, see
    :func:`move_to_pose`) [m]; 0 for every BO a process reaches in order."""
    start_to_goal_rotvec: F64 = field(init=False)
    """Rotation vector of R_goal R_start^T [rad] (derived)."""

    def __post_init__(self) -> None:
        rotvec = rotation_vector(self.goal_rotation @ self.start_rotation.T)
        object.__setattr__(self, "start_to_goal_rotvec", rotvec)


smoothstep = kernels.smoothstep
"""0 -> 1 over ``duration_s`` with zero slope at both ends (3 u^2 - 2 u^3), compiled."""


def min_jerk(t_s: float, duration_s: float) -> tuple[float, float, float]:
    """Minimum-jerk phase s, s_dot [1/s], s_ddot [1/s^2] with s: 0 -> 1 over ``duration_s``.

    Python floats on purpose: CPython's ``u**3`` is libm's ``pow``; numba computes it as products,
    which can differ in the last bit, and the golden runs were recorded with ``pow``.
    """
    if t_s >= duration_s:
        return 1.0, 0.0, 0.0
    u = max(0.0, t_s / duration_s)
    s = u**3 * (10.0 - 15.0 * u + 6.0 * u * u)
    ds = 30.0 * u * u * (1.0 - u) ** 2 / duration_s
    dds = 60.0 * u * (1.0 - 3.0 * u + 2.0 * u * u) / duration_s**2
    return s, ds, dds


def _hold(ctx: BOContext, position: F64, wrench: F64, rotation: F64 | None = None) -> Reference:
    return Reference(position, ctx.goal_rotation if rotation is None else rotation, ZERO6, ZERO6, wrench)


RETREAT_S = 1.0
"""Time of a recovery's straight rise before its move-to-pose line [s]: a 1-3 cm rise at a peak
speed of 1.9-5.6 cm/s (minimum jerk), slower than the 1 cm/s settling speed of pose_reached
times the 3 s line would allow, and far below the 6 s timeout once added to the line's 3 s."""


def move_to_pose(bo: rc.MoveToPose, t_s: float, ctx: BOContext) -> Reference:
    """BO1: minimum-jerk line from the start to goal + offset, orientation slerped to the goal's.

    Entered by a recovery (``ctx.retreat_m`` > 0) it first rises straight up by ``retreat_m``
    over :data:`RETREAT_S` (minimum jerk, the orientation held), then runs the line from there:
    retract, then traverse, as a cell program leaves a part. A tool that failed beside the mouth
    can rest below the part's top face, hooked over its side (a pushed plug 6 mm down the USB
    housing's flank); the straight line to the approach drags it into that side, where friction
    holds it until the move times out.
    """
    start = ctx.start_position
    if ctx.retreat_m > 0.0:
        if t_s < RETREAT_S:
            s, ds, dds = min_jerk(t_s, RETREAT_S)
            position = start.copy()
            position[2] += ctx.retreat_m * s
            twist = np.zeros(6)
            twist[2] = ctx.retreat_m * ds
            accel = np.zeros(6)
            accel[2] = ctx.retreat_m * dds
            return Reference(position, ctx.start_rotation, twist, accel, ZERO6)
        t_s -= RETREAT_S
        start = start.copy()
        start[2] += ctx.retreat_m
    s, ds, dds = min_jerk(t_s, bo.duration_s)
    pose = kernels.line_reference(
        start,
        ctx.start_rotation,
        ctx.goal_position,
        *bo.offset_m,
        ctx.start_to_goal_rotvec,
        s,
        ds,
        dds,
    )
    return Reference(*pose, ZERO6)


def establish_contact(bo: rc.EstablishContact, t_s: float, ctx: BOContext) -> Reference:
    """BO2: the pose reference descends at ``approach_speed`` (reached over 0.2 s) until
    ``max_travel`` below the start."""
    position, velocity = kernels.descent_reference(
        ctx.start_position, bo.approach_speed_m_s, _APPROACH_RAMP_S, bo.max_travel_m, t_s
    )
    return Reference(position, ctx.goal_rotation, velocity, ZERO6, ZERO6)


def _spiral(bo: rc.FindHole | rc.FindSocket, t_s: float, ctx: BOContext) -> Reference:
    """BO3/BO4: Archimedean spiral search in xy around the start, travelled at about ``speed``
    and circling at ``max_radius`` beyond it, while pressing down with f_d
    (:func:`~blendctl.control.kernels.spiral_reference`)."""
    position, wrench = kernels.spiral_reference(
        ctx.start_position, bo.pitch_m, bo.speed_m_s, bo.max_radius_m, bo.force_n, bo.force_ramp_s, t_s
    )
    return _hold(ctx, position, wrench)


def find_screw(bo: rc.FindScrew, t_s: float, ctx: BOContext) -> Reference:
    """BO5: press on the screw head; compliant xy lets the bit settle into the recess."""
    return _hold(ctx, ctx.start_position, kernels.down_force(bo.force_n * smoothstep(t_s, bo.force_ramp_s)))


def _push_in(bo: rc.Insert | rc.Plug, t_s: float, ctx: BOContext) -> Reference:
    """BO6/BO8: push down with f_d while wiggling the orientation in a circle about base x and y;
    x_d is the start xy at ``depth`` below the goal (:func:`~blendctl.control.kernels.push_in_reference`)."""
    position, rotation, wrench = kernels.push_in_reference(
        ctx.start_position,
        ctx.goal_position,
        ctx.goal_rotation,
        bo.depth_m,
        bo.force_n,
        bo.force_ramp_s,
        bo.wiggle.amplitude_rad,
        bo.wiggle.frequency_hz,
        t_s,
    )
    return _hold(ctx, position, wrench, rotation)


def screw(bo: rc.Screw, t_s: float, ctx: BOContext) -> Reference:
    """BO7: constant downward force on the push-to-trigger driver."""
    return _hold(ctx, ctx.start_position, kernels.down_force(bo.force_n * smoothstep(t_s, bo.force_ramp_s)))


def unplug(bo: rc.Unplug, t_s: float, ctx: BOContext) -> Reference:
    """BO9: intermittent pull along +z: a smooth pulse of ``pull_force`` for ``duty`` of each period."""
    phase = (t_s % bo.period_s) / bo.period_s
    pulse = math.sin(math.pi * phase / bo.duty) ** 2 if phase < bo.duty else 0.0
    return _hold(ctx, ctx.start_position, kernels.down_force(-bo.pull_force_n * pulse))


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

"""The robot's collision reflex: a first-order low-pass of the sensed f_ext against per-axis thresholds.

A Franka stops with a reflex error when its *estimated* external wrench passes the thresholds set
by libfranka's ``setCollisionBehavior`` (Cartesian force/torque per axis); the cell program then
calls ``automaticErrorRecovery()`` and carries on. Here the estimate is the momentum observer's
f_ext the controller sees (:class:`~blendctl.dynamics.MomentumObserver`, tared, with its sensor
noise), never the simulator's truth. The filter is the discrete first-order low-pass of a robot's
``_filtered`` signals,

    y_k = y_(k-1) + a (x_k - y_(k-1)),   a = 1 - exp(-dt / T_f),

the exact discretisation of T_f y' + y = x for a sample held over dt, so the response to a step
of height h is h (1 - exp(-t / T_f)) at the sample times whatever dt is.

Pure: numpy only, tested on hand-made signals (``tests/test_reflex.py``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from blendctl.state import F64

AXES: tuple[str, ...] = ("fx", "fy", "fz", "mx", "my", "mz")
"""The axes of f_ext, in its order: forces along base x, y, z [N], moments about them [Nm]."""


class Trip(NamedTuple):
    """Which threshold the filtered f_ext passed."""

    axis: str
    """One of :data:`AXES`."""
    value: float
    """The filtered f_ext on that axis, signed [N or Nm]."""
    threshold: float
    """That axis's threshold [N or Nm]."""


def lowpass_gain(dt_s: float, filter_s: float) -> float:
    """a of the first-order low-pass y += a (x - y) with time constant ``filter_s`` [s] at period
    ``dt_s`` [s]: 1 - exp(-dt / T_f); 1 (no filtering) for T_f = 0."""
    return 1.0 if filter_s <= 0.0 else -math.expm1(-dt_s / filter_s)


def lowpass(filtered: F64, sample: F64, gain: float) -> None:
    """One step of the low-pass, in place: ``filtered`` (6,) += gain (``sample`` - ``filtered``)."""
    filtered += gain * (sample - filtered)


def tripped(filtered: F64, thresholds: F64) -> Trip | None:
    """The axis whose |filtered| passes its threshold by the largest fraction, or None.

    Args:
        filtered: The filtered f_ext (6,) [N, Nm].
        thresholds: Per-axis thresholds (6,) [N, Nm], positive; the comparison is strict (>).
    """
    ratio = np.abs(filtered) / thresholds
    i = int(np.argmax(ratio))
    if ratio[i] <= 1.0:
        return None
    return Trip(AXES[i], float(filtered[i]), float(thresholds[i]))


class CollisionReflex:
    """The filter's state and the thresholds of one run: :meth:`update` once per control step.

    Args:
        force_n: Force thresholds along base x, y, z (3,) [N].
        torque_nm: Moment thresholds about base x, y, z (3,) [Nm].
        filter_s: Time constant T_f of the low-pass [s].
        dt_s: Control period [s].
    """

    def __init__(
        self, force_n: tuple[float, ...], torque_nm: tuple[float, ...], filter_s: float, dt_s: float
    ) -> None:
        self.thresholds = np.array([*force_n, *torque_nm], dtype=float)
        self._gain = lowpass_gain(dt_s, filter_s)
        self.filtered = np.zeros(6)
        """The filtered f_ext (6,) [N, Nm]."""

    def update(self, wrench_ext: F64) -> Trip | None:
        """Filter this step's sensed f_ext (6,) [N, Nm]; the threshold it passes, or None."""
        lowpass(self.filtered, wrench_ext, self._gain)
        return tripped(self.filtered, self.thresholds)

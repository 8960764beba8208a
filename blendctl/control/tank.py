"""Virtual energy tank, equations (25)-(27)."""

from __future__ import annotations

from typing import NamedTuple

from blendctl.control import kernels
from blendctl.state import F64


class TankState(NamedTuple):
    """Tank level and valve after a step."""

    energy_j: float
    """E_tank [J]."""
    valve: float
    """rho of (26) in {0, 1}."""


def valve(energy_j: float) -> float:
    """rho of (26): 1 while E_tank > 0, else 0."""
    return 1.0 if energy_j > 0.0 else 0.0


def tank_power(twist: F64, wrench: F64) -> float:
    """P of (25): x_dot^T f'_ctrl [W], the power the controller's task wrench injects."""
    return float(twist @ wrench)


def controller_power(dq: F64, tau_applied: F64, gravity_torque: F64) -> float:
    """The power the controller injects through the torques it applies [W].

    q_dot^T (tau - g(q)) with tau after clipping: with tau = J^T f' + N^T tau_posture this is
    x_dot^T f' of (25) (x_dot = J q_dot) plus the null-space posture term's power, and it stays
    exact when the torque limits clip tau. Gravity compensation is not the controller's work.
    """
    return kernels.controller_power(dq, tau_applied, gravity_torque)


def tank_step(energy_j: float, power_w: float, dt_s: float, cap_j: float | None) -> TankState:
    """Integrate (25) over one step with the injected power and gate with (26).

    Positive power (the controller doing work on the robot and its environment) drains the
    tank; negative power (braking, damping) refills it, up to ``cap_j`` when the recipe sets
    one. With the valve closed no power flows (the run ends as a safety stop).
    """
    energy = energy_j - dt_s * power_w
    if cap_j is not None:
        energy = min(energy, cap_j)
    return TankState(energy, valve(energy))

"""Virtual energy tank, equations (25)-(27)."""

from __future__ import annotations

from dataclasses import dataclass

from blendctl.state import F64


@dataclass(frozen=True, slots=True)
class TankState:
    """Tank level and valve after a step."""

    energy_j: float
    """E_tank [J]."""
    valve: float
    """rho of (26) in {0, 1}."""


def valve(energy_j: float) -> float:
    """rho of (26): 1 while E_tank > 0, else 0."""
    return 1.0 if energy_j > 0.0 else 0.0


def tank_power(twist: F64, wrench: F64) -> float:
    """P of (25): x_dot^T f'_ctrl [W], the power the controller injects."""
    return float(twist @ wrench)


def tank_step(energy_j: float, twist: F64, wrench: F64, dt_s: float, cap_j: float | None) -> TankState:
    """Integrate (25) over one step and gate with (26).

    ``wrench`` is the wrench actually applied, rho f'_ctrl of (27): with the valve closed no
    power flows and the tank stays where it is. Negative power (braking, damping) refills
    the tank, up to ``cap_j`` when the recipe sets one.
    """
    energy = energy_j - dt_s * tank_power(twist, wrench)
    if cap_j is not None:
        energy = min(energy, cap_j)
    return TankState(energy, valve(energy))

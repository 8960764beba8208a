"""Hand-made robot snapshots for tests that need no simulator."""

from __future__ import annotations

import numpy as np

from blendctl.state import RobotState

DOWN = np.diag([1.0, -1.0, -1.0])
"""The tool-down orientation R_down."""


def make_state(**overrides: object) -> RobotState:
    """A hand-made snapshot: identity Cartesian inertia, tool pointing down at (0.4, 0, 0.2)."""
    rng = np.random.default_rng(0)
    jac = rng.normal(size=(6, 7))
    mass = np.eye(7) * 2.0
    minv = np.linalg.inv(mass)
    lam = np.linalg.inv(jac @ minv @ jac.T)
    fields: dict[str, object] = dict(
        t_s=0.0,
        q=np.zeros(7),
        dq=np.zeros(7),
        tau_measured=np.arange(7, dtype=float),
        position=np.array([0.4, 0.0, 0.2]),
        rotation=DOWN.copy(),
        twist=np.zeros(6),
        jacobian=jac,
        mass_matrix=mass,
        lambda_c=np.eye(6) * 4.0,
        coriolis=np.zeros((7, 7)),
        jdot=np.zeros((6, 7)),
        jbar=minv @ jac.T @ lam,
        gravity_torque=np.zeros(7),
        wrench_ext=np.zeros(6),
    )
    fields.update(overrides)
    return RobotState(**fields)  # type: ignore[arg-type]

"""Pinocchio dynamics at the tool tip and the torque-based external-wrench observer.

Per control step :class:`PandaDynamics` evaluates, from (q, q_dot) alone, the tool-tip
Jacobian J, the joint inertia M, the Coriolis matrix C and gravity g, and from them the
Cartesian quantities of (1): M_C = (J M^-1 J^T)^-1, C_C = Jbar^T C Jbar - M_C Jdot Jbar and
f_g = Jbar^T g with the dynamically consistent inverse Jbar = M^-1 J^T M_C.

:class:`MomentumObserver` estimates the external joint torque with the generalised-
momentum observer (De Luca et al.):

    r_k = K_o (p_k - p_0 - sum_{i<k} (tau_i + C_i^T q_dot_i - g_i + r_i) dt),   p = M q_dot,

which converges to tau_ext with time constant 1/K_o, and maps it to the tool tip as
f_ext = Jbar^T r (exact when the contact acts on the tool).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from blendctl.control import kernels
from blendctl.control.pqm import GRAVITY_UP_M_S2
from blendctl.sim.robot import TIP_FRAME
from blendctl.state import F64, RobotState

_GRAVITY_UP_M_S2 = float(GRAVITY_UP_M_S2[2])  # g of (9)


class PandaDynamics:
    """Rigid-body dynamics of the Panda with its tool, from the URDF text MuJoCo also compiles."""

    def __init__(self, urdf_xml: str) -> None:
        self.urdf_xml = urdf_xml
        """The URDF text the model was built from (the run log stores it)."""
        self.model = pin.buildModelFromXML(urdf_xml)
        self.data = self.model.createData()
        self.tip_frame_id = self.model.getFrameId(TIP_FRAME)
        self.nv = self.model.nv
        self._lower = np.tril_indices(self.nv, -1)
        probe = pin.crba(self.model, self.data, pin.neutral(self.model))
        self._upper_only = bool(probe[1, 0] == 0.0 and probe[0, 1] != 0.0)

    def compute(self, q: F64, dq: F64) -> tuple[F64, F64, F64, F64, F64, F64, F64]:
        """Evaluate M, Minv, C, g, J, Jdot and the tool-tip placement at (q, q_dot).

        Returns:
            (M (7,7), Minv (7,7), C (7,7), g (7,), J (6,7), Jdot (6,7), oMf (4,4)).
        """
        # pinocchio's Python bindings return copies, so the arrays stay valid after the next call.
        model, data, fid = self.model, self.data, self.tip_frame_id
        pin.computeJointJacobiansTimeVariation(model, data, q, dq)  # also kinematics and J
        mass = pin.crba(model, data, q)
        minv = pin.computeMinverse(model, data, q)
        if self._upper_only:  # pinocchio < 4 fills the upper triangle only
            mass[self._lower] = mass.T[self._lower]
            minv[self._lower] = minv.T[self._lower]
        cor = pin.computeCoriolisMatrix(model, data, q, dq)
        grav = pin.computeGeneralizedGravity(model, data, q)
        jac = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        jdot = pin.getFrameJacobianTimeVariation(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        tip = pin.updateFramePlacement(model, data, fid)
        return mass, minv, cor, grav, jac, jdot, tip.homogeneous

    def snapshot(
        self,
        t_s: float,
        q: F64,
        dq: F64,
        tau_measured: F64,
        terms: tuple[F64, F64, F64, F64, F64, F64, F64],
        observer: MomentumObserver,
        wrench_noise: F64,
        wrench_bias: F64,
        goal_position: F64,
        tool_mass_kg: float,
    ) -> tuple[RobotState, F64, bool]:
        """Assemble the :class:`RobotState` of (1) from :meth:`compute`'s terms, and its PQMs.

        One compiled call (:func:`~blendctl.control.kernels.sensed_task_space`) advances the
        observer with ``tau_measured``, maps its tau_ext to the tool tip and computes s_t of
        (7)-(9) from the result (as :func:`~blendctl.control.pqm.pqm_vector` does).

        Args:
            observer: The momentum observer of this run; advanced by one step.
            wrench_noise: Sensor noise added to f_ext = Jbar^T tau_ext (6,) [N, Nm].
            wrench_bias: Tare bias subtracted from f_ext (6,) [N, Nm] (:class:`ForceTare`).
            goal_position: Believed execution position x_goal (3,) [m] of x~_dist in (7).
            tool_mass_kg: m_t of (8)-(9) [kg].

        Returns:
            (the snapshot, s_t (32,), whether every element of s_t is finite). Pose, twist,
            f_ext and tau_j all derive from q and q_dot, so a NaN anywhere in them shows there.
        """
        mass, minv, cor, grav, jac, jdot, placement = terms
        position, rotation, lambda_c, jbar, twist, wrench_ext, pqm, finite = kernels.sensed_task_space(
            placement,
            mass,
            minv,
            cor,
            grav,
            jac,
            dq,
            tau_measured,
            wrench_noise,
            wrench_bias,
            observer.p0,
            observer.integral,
            observer.previous_terms,
            observer.gain,
            observer.dt,
            observer.advance(),
            goal_position,
            tool_mass_kg,
            _GRAVITY_UP_M_S2,
        )
        state = RobotState(
            t_s=t_s,
            q=q,
            dq=dq,
            tau_measured=tau_measured,
            position=position,
            rotation=rotation,
            twist=twist,
            jacobian=jac,
            mass_matrix=mass,
            lambda_c=lambda_c,
            coriolis=cor,
            jdot=jdot,
            jbar=jbar,
            gravity_torque=grav,
            wrench_ext=wrench_ext,
        )
        return state, pqm, finite


class MomentumObserver:
    """Generalised-momentum observer of the external joint torque (see module docstring).

    Args:
        gain_1_s: Observer gain K_o [1/s]; the estimate is a first-order filter of tau_ext
            with this bandwidth.
        dt_s: Control period [s].
    """

    def __init__(self, gain_1_s: float, dt_s: float, n_joints: int = 7) -> None:
        self.gain = gain_1_s
        self.dt = dt_s
        self.p0 = np.zeros(n_joints)
        """Momentum p = M q_dot at the first step [kg m^2/s] (set by that step)."""
        self.integral = np.zeros(n_joints)
        """The sum of (tau + C^T q_dot - g + r) dt so far [Nm s]."""
        self.previous_terms = np.zeros(n_joints)
        """tau-free part of the last step's integrand, C^T q_dot - g + r [Nm]."""
        self._started = False

    def advance(self) -> bool:
        """Note that a step is about to run; whether it is the first (which sets p_0)."""
        first = not self._started
        self._started = True
        return first


class ForceTare:
    """Zeroes the f_ext estimate: its mean over a still window at the start of the run is its bias.

    Like a force-torque sensor's tare: the observer's estimate carries a bias (the nominal
    tool's model against the true one, sensor offsets). Over ``[from_s, to_s)`` the estimate is
    averaged; from the first step after the window the mean is subtracted, fixed from then on.

    Args:
        window_s: (from, to) of the averaging window [s] (``simulation.tare_window_s``).
    """

    def __init__(self, window_s: tuple[float, float]) -> None:
        self._from_s, self._to_s = window_s
        self._sum = np.zeros(6)
        self._n = 0
        self.bias = np.zeros(6)
        """The bias subtracted from f_ext (6,) [N, Nm]; zero until the window ends."""

    def update(self, t_s: float, wrench_ext: F64) -> None:
        """Take this step's f_ext estimate (6,) [N, Nm] (already tared with the current bias)."""
        if self._from_s <= t_s < self._to_s:
            self._sum += wrench_ext
            self._n += 1
        elif t_s >= self._to_s and self._n:
            self.bias, self._n = self._sum / self._n, 0  # fixed from here on


REACH_TOLERANCE_M = 1e-3
"""How close the kinematics must bring the tool tip to a pose for it to count as reachable [m]."""


def reach_error(
    dyn: PandaDynamics, position: F64, rotation: F64, q_start: F64, iterations: int = 300
) -> float:
    """How far [m] the tool tip stays from ``position`` (3,) at orientation ``rotation`` (3, 3), base
    frame, at best within the joint limits: 0 where the Panda reaches the pose with its tool.

    Damped least squares from ``q_start`` (7,) [rad] (the start configuration, tool down), each
    step clipped to the joint limits; the position and orientation errors are driven together.
    A pose the recipe asks for that stays more than :data:`REACH_TOLERANCE_M` away cannot be
    worked at: the run would end in a timeout with no hint why.
    """
    model, data, fid = dyn.model, dyn.data, dyn.tip_frame_id
    lower, upper = model.lowerPositionLimit, model.upperPositionLimit
    q = np.clip(np.asarray(q_start, dtype=float), lower, upper)
    damping_sq = 1e-4  # lambda^2 of the damped pseudo-inverse [m^2]
    best = np.inf
    for _ in range(iterations):
        pin.framesForwardKinematics(model, data, q)
        tip = data.oMf[fid]
        err = np.concatenate([position - tip.translation, pin.log3(rotation @ tip.rotation.T)])
        miss = float(np.linalg.norm(err[:3]))
        best = min(best, miss) if np.linalg.norm(err[3:]) < 1e-2 else best
        if miss < 0.1 * REACH_TOLERANCE_M and np.linalg.norm(err[3:]) < 1e-3:
            return 0.0
        jac = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)
        step = jac.T @ np.linalg.solve(jac @ jac.T + damping_sq * np.eye(6), err)
        q = np.clip(q + step, lower, upper)
    return float(best)

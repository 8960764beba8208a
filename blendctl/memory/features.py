"""The detectors' input transform: from the logged s_t of (7) to what says a BO is done.

The log keeps the paper's 32 PQMs as they are (:data:`blendctl.vocabulary.PQM_NAMES`). Fed
to the BiLSTM raw, they tell the model *where* the robot is -- the absolute tip pose, and joint
torques whose level is set by gravity in the arm's configuration -- and a model trained at a few
places learns those places: at position A (tip 94 mm high, above every old training height) the
search detectors took a tool resting on the flat for "found". The transform re-references each
window so that it means the same wherever the process runs, and is applied inside the model
(:meth:`blendctl.memory.model.BiLSTMDetector.logits`), so training and the control loop cannot
apply it differently. Its name is stored in the model's sidecar.

``relative`` (the default), per window of T samples, with R_0 the tool's orientation at the
window's first sample (R = Exp(r) R_down, r the logged rotation vector):

* position change since the window's start, in the tool frame: R_0^T (p_t - p_0) [m];
* orientation change since the window's start, in the tool frame: vee(R_0^T R_t) [rad]
  (the skew part; exact to O(theta^3), and theta is milliradians within 0.5 s);
* twist and f_ext in the tool frame of R_0: R_0^T v, R_0^T omega, R_0^T f, R_0^T m;
* joint torques relative to the window's start: tau_t - tau_0 [Nm] (the configuration's
  gravity level cancels, the change a contact event makes stays);
* x~_dist = x - x_goal (already relative to the believed goal) in the tool frame; ||x~_dist||,
  E_KE (8), E_PE (9) and E_PE_dot as logged (they depend on height *relative to the goal* and
  on speed only).

So a window moved in absolute position, turned about the vertical (yaw) or lifted to another
joint-torque level gives exactly the same features (``tests/test_memory.py``).

``absolute``: the logged s_t unchanged (the paper's input), kept for the ablation in docs/tactile-memory.md.
"""

from __future__ import annotations

import torch

from blendctl.vocabulary import N_PQM, PQM_NAMES

RELATIVE = "relative"
ABSOLUTE = "absolute"
TRANSFORMS: tuple[str, ...] = (RELATIVE, ABSOLUTE)
"""Known input transforms; a model file naming another is refused."""

DEFAULT_TRANSFORM = RELATIVE

_AXES = ("x", "y", "z")
RELATIVE_NAMES: tuple[str, ...] = (
    *(f"dp_tool_{a}" for a in _AXES),
    *(f"drot_tool_{a}" for a in _AXES),
    *(f"v_tool_{a}" for a in _AXES),
    *(f"w_tool_{a}" for a in _AXES),
    *(f"f_tool_{a}" for a in _AXES),
    *(f"m_tool_{a}" for a in _AXES),
    *(f"dtau_j{i}" for i in range(1, 8)),
    *(f"dist_tool_{a}" for a in _AXES),
    "dist_norm",
    "e_ke",
    "e_pe",
    "e_pe_dot",
)
"""Feature names of the ``relative`` transform, in order (32)."""

GROUPS: dict[str, tuple[int, ...]] = {
    "position": (0, 1, 2),
    "orientation": (3, 4, 5),
    "twist": tuple(range(6, 12)),
    "f_ext": tuple(range(12, 18)),
    "tau_j": tuple(range(18, 25)),
    "dist_to_goal": (25, 26, 27, 28),
    "e_ke": (29,),
    "e_pe": (30, 31),
}
"""Channel groups (the same indices in both transforms), for the channel ablation."""

_ROT_TOOL_DOWN = torch.tensor([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])


def feature_names(name: str) -> tuple[str, ...]:
    """The 32 feature names the model sees under transform ``name``."""
    return RELATIVE_NAMES if name == RELATIVE else PQM_NAMES


def _skew(v: torch.Tensor) -> torch.Tensor:
    """Skew matrices (..., 3, 3) of vectors (..., 3)."""
    z = torch.zeros_like(v[..., 0])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return torch.stack(
        (torch.stack((z, -w, y), -1), torch.stack((w, z, -x), -1), torch.stack((-y, x, z), -1)), -2
    )


def rotation_matrix(rotvec: torch.Tensor) -> torch.Tensor:
    """Exp of rotation vectors (..., 3) [rad] as matrices (..., 3, 3) (Rodrigues)."""
    angle = torch.linalg.vector_norm(rotvec, dim=-1, keepdim=True)
    small = angle < 1e-8
    safe = torch.where(small, torch.ones_like(angle), angle)
    k = _skew(rotvec / safe)
    s = torch.where(small, torch.zeros_like(angle), torch.sin(angle))[..., None]
    c = torch.where(small, torch.zeros_like(angle), 1.0 - torch.cos(angle))[..., None]
    eye = torch.eye(3, dtype=rotvec.dtype, device=rotvec.device).expand(k.shape)
    return eye + s * k + c * (k @ k)


def _relative(w: torch.Tensor) -> torch.Tensor:
    """The ``relative`` transform of raw windows (B, T, 32)."""
    down = _ROT_TOOL_DOWN.to(w.dtype)
    rot = rotation_matrix(w[..., 3:6]) @ down  # (B, T, 3, 3) tool in base
    rot0_t = rot[:, :1].transpose(-1, -2)  # (B, 1, 3, 3) base -> tool frame at the start

    def in_tool(v: torch.Tensor) -> torch.Tensor:  # (B, T, 3) base -> (B, T, 3) tool frame
        return (rot0_t @ v[..., None])[..., 0]

    rel = rot0_t @ rot  # R_0^T R_t
    drot = 0.5 * torch.stack(
        (rel[..., 2, 1] - rel[..., 1, 2], rel[..., 0, 2] - rel[..., 2, 0], rel[..., 1, 0] - rel[..., 0, 1]),
        -1,
    )
    return torch.cat(
        (
            in_tool(w[..., 0:3] - w[:, :1, 0:3]),
            drot,
            in_tool(w[..., 6:9]),
            in_tool(w[..., 9:12]),
            in_tool(w[..., 12:15]),
            in_tool(w[..., 15:18]),
            w[..., 18:25] - w[:, :1, 18:25],
            in_tool(w[..., 25:28]),
            w[..., 28:32],
        ),
        -1,
    )


def apply(windows: torch.Tensor, name: str) -> torch.Tensor:
    """Features (B, T, 32) the model sees, from raw PQM windows (B, T, 32), under ``name``."""
    if windows.shape[-1] != N_PQM:
        raise ValueError(f"windows must have {N_PQM} PQMs per step, got {windows.shape[-1]}")
    if name == RELATIVE:
        return _relative(windows)
    if name == ABSOLUTE:
        return windows
    raise ValueError(f"unknown input transform {name!r}; known: {', '.join(TRANSFORMS)}")

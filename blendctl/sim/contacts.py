"""Contact forces read from the MuJoCo solver: the ground truth the controller never sees.

With elliptic friction cones the force of contact i is ``efc_force[efc_address_i : + dim_i]``
in its contact frame (normal first), exactly what ``mj_contactForce`` returns; MuJoCo's
convention is that this force acts on ``geom[1]`` (and its opposite on ``geom[0]``). The sum
runs in a compiled loop because it is evaluated every control step over tens of contacts; each
contact field handed to it is a fresh strided view into MuJoCo's contact structs (about 0.5 us
each), so it reads as few of them as it can.
"""

from __future__ import annotations

import mujoco
import numpy as np
from numba import njit, types

from blendctl.state import F64

_V = types.float64[::1]
_B = types.boolean[::1]
# strided views into MuJoCo's contact structs
_IA = types.int32[:]
_IM = types.int32[:, :]
_MA = types.float64[:, :]


def geom_mask(model: mujoco.MjModel, geom_ids: frozenset[int] | set[int]) -> np.ndarray:
    """Boolean lookup (ngeom,) that is True for ``geom_ids``."""
    mask = np.zeros(model.ngeom, dtype=np.bool_)
    mask[list(geom_ids)] = True
    return mask


def contact_wrench(
    data: mujoco.MjData, on: np.ndarray, by: np.ndarray, normal_by: np.ndarray, point: F64
) -> tuple[F64, float, F64]:
    """Wrench on the geoms of mask ``on`` from contacts with geoms of mask ``by``, about ``point``.

    Args:
        point: (3,) C-contiguous float64 [m], e.g. a row of ``data.xpos`` (the compiled sum takes
            no other layout).

    Returns:
        ((6,) force [N] and moment about ``point`` [Nm] in the world frame; of those contacts
        whose other geom is in ``normal_by``: the sum of their normal-force magnitudes [N], and
        the net force (3,) [N] the ``on`` geoms exert on them, their forces summed as vectors in
        the world frame).
    """
    if data.ncon == 0:
        return np.zeros(6), 0.0, np.zeros(3)
    con = data.contact
    return _sum_contacts(
        con.geom, con.efc_address, con.dim, con.frame, con.pos, data.efc_force, on, by, normal_by, point
    )


@njit(types.Tuple((_V, types.float64, _V))(_IM, _IA, _IA, _MA, _MA, _V, _B, _B, _B, _V), cache=True)
def _sum_contacts(
    geom: np.ndarray,
    efc_address: np.ndarray,
    dim: np.ndarray,
    frame: np.ndarray,
    pos: np.ndarray,
    efc_force: np.ndarray,
    on: np.ndarray,
    by: np.ndarray,
    normal_by: np.ndarray,
    point: np.ndarray,
) -> tuple[np.ndarray, float, np.ndarray]:  # pragma: no cover - compiled
    """See :func:`contact_wrench`."""
    wrench = np.zeros(6)
    normal = 0.0
    net_on_other = np.zeros(3)  # what ``on`` exerts on the ``normal_by`` geoms: minus what it receives
    for i in range(geom.shape[0]):
        g1, g2 = geom[i, 0], geom[i, 1]
        if on[g1] and by[g2]:
            sign, other = -1.0, g2  # geom[0] receives the opposite of the force on geom[1]
        elif on[g2] and by[g1]:
            sign, other = 1.0, g1
        else:
            continue
        adr = efc_address[i]
        if adr < 0:
            continue
        n = min(dim[i], 3)
        f0 = efc_force[adr]
        f1 = efc_force[adr + 1] if n > 1 else 0.0
        f2 = efc_force[adr + 2] if n > 2 else 0.0
        fx = sign * (frame[i, 0] * f0 + frame[i, 3] * f1 + frame[i, 6] * f2)
        fy = sign * (frame[i, 1] * f0 + frame[i, 4] * f1 + frame[i, 7] * f2)
        fz = sign * (frame[i, 2] * f0 + frame[i, 5] * f1 + frame[i, 8] * f2)
        r0, r1, r2 = pos[i, 0] - point[0], pos[i, 1] - point[1], pos[i, 2] - point[2]
        wrench[0] += fx
        wrench[1] += fy
        wrench[2] += fz
        wrench[3] += r1 * fz - r2 * fy
        wrench[4] += r2 * fx - r0 * fz
        wrench[5] += r0 * fy - r1 * fx
        if normal_by[other]:
            normal += f0
            net_on_other[0] -= fx
            net_on_other[1] -= fy
            net_on_other[2] -= fz
    return wrench, normal, net_on_other

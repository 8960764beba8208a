"""Sigmoid policy blending, equations (14)-(20)."""

from __future__ import annotations

import math

import numpy as np

from blendctl.control import kernels
from blendctl.state import F64


def normalised_blend_time(t_s: float, blend_start_s: float, blend_duration_s: float) -> float:
    """t_norm of (14): (t_c - t_blend) / T_blend [-]."""
    return (t_s - blend_start_s) / blend_duration_s


def blend_alpha(t_norm: float, sharpness: float) -> float:
    """alpha of (15): 1 / (1 + exp(-l (t_norm - 0.5))), held at 0 before and 1 after the blend.

    Inside the blend (15) is used as written; it starts at 1/(1 + e^{l/2}) rather than 0, so
    entering and leaving the blend steps the weights by that amount (0.7 % for l = 10).
    """
    if t_norm <= 0.0:
        return 0.0
    if t_norm >= 1.0:
        return 1.0
    return 1.0 / (1.0 + math.exp(-sharpness * (t_norm - 0.5)))


def blend_weights(n_bos: int, current: int, alpha: float, target: int | None = None) -> F64:
    """w_BO for every BO of the process, (16)-(19): w_current = 1 - alpha, w_target = alpha, others 0.

    ``target`` is the next BO (``current + 1``) by default; a recovery blends back into an earlier
    one. With no BO to blend into (``current`` the last), ``current`` gets weight 1.
    """
    dst = current + 1 if target is None else target
    w = np.zeros(n_bos)
    if dst < n_bos and dst != current:
        w[current] = 1.0 - alpha
        w[dst] = alpha
    else:
        w[current] = 1.0
    return w


def blended_wrench(weights: F64, wrenches: F64) -> F64:
    """f'_ctrl of (20)-(21): sum_BO w_BO f_ctrl,BO, summed in BO order.

    ``wrenches`` is (n_bos, 6); rows of BOs with zero weight add exact zeros. Written out
    (:func:`~blendctl.control.kernels.mat_vec`), not numpy's ``@``: the BLAS behind ``@`` picks its
    kernel per CPU and rounds differently on each (an AMD EPYC's fuses multiply-adds), so the same
    seed blended to other bits on another machine.
    """
    return kernels.mat_vec(wrenches.T, weights)

"""Planar chain geometry: link angles and link centre poses from heading, centre of mass and
joint angles (q_i = θ_{i+1} - θ_i, mean θ_i = θ: the estimator's heading definition; links
chained end to end and shifted so that their centre of mass is (p_x, p_y)). Pure numpy."""

from __future__ import annotations

import numpy as np



def link_angles(theta: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Absolute link angles (..., N) from heading θ (...) and joint angles q (..., N-1) [rad]."""
    rel = np.concatenate([np.zeros(q.shape[:-1] + (1,)), np.cumsum(q, axis=-1)], axis=-1)
    return rel - rel.mean(-1, keepdims=True) + theta[..., None]


def chain_poses(theta, px, py, q, link_length: float) -> np.ndarray:
    """Link centre poses (..., N, 3) = (x [m], y [m], angle [rad]) of an equal-link chain
    with heading θ, centre of mass (p_x, p_y) and joint angles q (..., N-1)."""
    ang = link_angles(np.asarray(theta), np.asarray(q))
    dx, dy = link_length * np.cos(ang), link_length * np.sin(ang)
    # centre of link i = sum of the full links before it + half of link i
    cx = np.cumsum(dx, -1) - 0.5 * dx
    cy = np.cumsum(dy, -1) - 0.5 * dy
    cx = cx - cx.mean(-1, keepdims=True) + np.asarray(px)[..., None]
    cy = cy - cy.mean(-1, keepdims=True) + np.asarray(py)[..., None]
    return np.stack([cx, cy, ang], axis=-1)

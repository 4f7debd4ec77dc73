"""Jaw contacts by ray casting and the two-contact antipodal (Nguyen) force-closure test (graspnet.md §c.4-§c.5).

The jaws close along the fingertip line: centre c = t + depth * approach, axis = closing direction, jaw
start points g1 = c - (w/2) axis and g2 = c + (w/2) axis. Jaw 1 moves along +axis, jaw 2 along -axis, each
over its half line of length w/2; the contact is the first mesh surface met, its normal the face normal.
Deviation: the evaluator finds contacts on a signed-distance grid (dex-net); we cast rays on the mesh, so
its "exactly linear SDF gives no contact" quirk (§c.8.8) has no counterpart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gtg_data.open3d_import import load_open3d


@dataclass(frozen=True, kw_only=True)
class Contacts:
    """Per grasp: contact points p1, p2 (N,3), unit face normals n1, n2 (N,3), hit flags (N,) bool."""

    p1: np.ndarray
    n1: np.ndarray
    hit1: np.ndarray
    p2: np.ndarray
    n2: np.ndarray
    hit2: np.ndarray


def cast_jaws(raycaster, centers: np.ndarray, axes: np.ndarray, widths: np.ndarray) -> Contacts:
    """Both jaws of N grasps against one Open3D RaycastingScene, in the scene's (object) frame: 2N rays at once."""
    o3d = load_open3d()

    c = np.asarray(centers, np.float64)
    a = np.asarray(axes, np.float64)
    a = a / np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-12)
    half = 0.5 * np.asarray(widths, np.float64)
    g1 = c - half[:, None] * a
    g2 = c + half[:, None] * a
    rays = np.concatenate([np.hstack([g1, a]), np.hstack([g2, -a])]).astype(np.float32)
    ans = raycaster.cast_rays(o3d.core.Tensor(rays))
    t_hit = ans["t_hit"].numpy().astype(np.float64)
    normals = ans["primitive_normals"].numpy().astype(np.float64)
    n = len(c)
    lim = np.concatenate([half, half])
    hit = np.isfinite(t_hit) & (t_hit <= lim) & (lim > 0)
    t_hit = np.where(hit, t_hit, 0.0)
    pts = rays[:, :3].astype(np.float64) + t_hit[:, None] * rays[:, 3:].astype(np.float64)
    nn = normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    return Contacts(p1=pts[:n], n1=nn[:n], hit1=hit[:n], p2=pts[n:], n2=nn[n:], hit2=hit[n:])


def contact_angles(c: Contacts, eps: float = 1e-9) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """alpha_1, alpha_2 (rad, folded into [0, pi/2]) between the contact line and each normal; valid mask.

    alpha_i = arccos(|n_i . (p_j - p_i)| / |p_j - p_i|). Invalid: a jaw missed or the contacts coincide.
    """
    d = c.p2 - c.p1
    dist = np.linalg.norm(d, axis=1)
    valid = c.hit1 & c.hit2 & (dist > eps)
    u = d / np.maximum(dist, eps)[:, None]
    cos1 = np.clip(np.abs(np.sum(c.n1 * u, axis=1)), 0.0, 1.0)
    cos2 = np.clip(np.abs(np.sum(c.n2 * u, axis=1)), 0.0, 1.0)
    return np.arccos(cos1), np.arccos(cos2), valid


def min_friction(c: Contacts) -> np.ndarray:
    """Exact minimum friction coefficient for force closure, tan(max(alpha_1, alpha_2)); inf when invalid."""
    a1, a2, valid = contact_angles(c)
    mu = np.tan(np.maximum(a1, a2))
    return np.where(valid, mu, np.inf)


def quantize_mu(mu_min: np.ndarray, grid, rtol: float = 1e-9) -> np.ndarray:
    """Smallest grid value >= mu_min (the evaluator's walk over its friction list); -1 when none.

    Force closure at mu holds iff alpha <= arctan(mu), i.e. mu_min <= mu; `rtol` absorbs float noise at
    exact cone angles (e.g. 45 deg vs mu = 1.0).
    """
    g = np.sort(np.asarray(grid, np.float64))
    mu = np.asarray(mu_min, np.float64)
    idx = np.searchsorted(g * (1 + rtol), mu, side="left")
    out = np.full(mu.shape, -1.0)
    ok = idx < len(g)
    out[ok] = g[idx[ok]]
    return out

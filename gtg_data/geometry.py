"""Small rigid-transform and point-cloud helpers used everywhere (numpy; one compiled voxel kernel)."""

from __future__ import annotations

import numpy as np

from gtg_data.jit import kernel


def quat_wxyz_to_matrix(q) -> np.ndarray:
    """Rotation matrix of a (possibly unnormalised) scalar-first quaternion (w, x, y, z)."""
    q = np.asarray(q, np.float64)
    q = q / np.linalg.norm(q)
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat_wxyz(R) -> np.ndarray:
    """Scalar-first unit quaternion of a rotation matrix (w >= 0)."""
    R = np.asarray(R, np.float64)
    tr = np.trace(R)
    if tr > 0:
        s = np.sqrt(tr + 1.0) * 2
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def make_transform(R, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def invert_transform(T) -> np.ndarray:
    T = np.asarray(T, np.float64)
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def transform_points(T, points) -> np.ndarray:
    """Apply a 4x4 transform to (N, 3) points."""
    T = np.asarray(T)
    return np.asarray(points) @ T[:3, :3].T + T[:3, 3]


def rotation_about_axis(axis, angle) -> np.ndarray:
    """Rodrigues rotation matrix about a unit axis."""
    axis = np.asarray(axis, np.float64)
    axis = axis / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def voxel_downsample_mean(points: np.ndarray, voxel: float) -> np.ndarray:
    """Open3D's voxel_down_sample semantics: grid anchored at min(points) - voxel/2, one mean point per voxel.

    This is what the GraspNet evaluator applies (voxel 0.008) to the model vertices (graspnet.md §c.1).
    Voxels come out in lexicographic (ix, iy, iz) order, each the mean of its points summed in input
    order: a compiled hash-grid pass (:func:`_voxel_sums_kernel`), bit for bit
    :func:`voxel_downsample_mean_reference`.
    """
    points = np.ascontiguousarray(points, np.float64)
    if len(points) == 0:
        return points.reshape(0, 3)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {points.shape}")
    voxel = float(voxel)
    lo, hi = _bounds_kernel(points)  # (NaN propagates as in numpy's min/max)
    if not (np.isfinite(lo).all() and np.isfinite(hi).all() and np.isfinite(voxel) and voxel > 0):
        return voxel_downsample_mean_reference(points, voxel)  # NaN/inf rows or a bad size: numpy's own semantics
    origin = lo - voxel * 0.5
    dims = np.floor((hi - origin) / voxel) + 1
    if float(dims[0]) * float(dims[1]) * float(dims[2]) >= 2.0**62:  # astronomically large extent
        return voxel_downsample_mean_reference(points, voxel)
    keys, sums, counts = _voxel_sums_kernel(points, origin, voxel, dims.astype(np.int64))
    order = np.argsort(keys)  # the linear key sorts as (ix, iy, iz) lexicographically; keys are unique
    return sums[order] / counts[order, None]


def voxel_downsample_mean_reference(points: np.ndarray, voxel: float) -> np.ndarray:
    """NumPy reference of :func:`voxel_downsample_mean` (row-wise ``np.unique`` and ``np.add.at``)."""
    points = np.asarray(points, np.float64)
    if len(points) == 0:
        return points.reshape(0, 3)
    origin = points.min(axis=0) - voxel * 0.5
    idx = np.floor((points - origin) / voxel).astype(np.int64)
    _, inverse, counts = np.unique(idx, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, inverse, points)
    return sums / counts[:, None]


def voxel_bounds(points: np.ndarray):
    """Per-axis (min, max) of contiguous float64 (N, 3) points, N >= 1, in one compiled pass (NaN: both NaN)."""
    return _bounds_kernel(points)


def column_bounds(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-column (min, max) of a 2-D array with at least one row, in one compiled pass.

    The same values as ``values.min(axis=0)`` and ``values.max(axis=0)`` (a NaN makes its column NaN in
    both), but NumPy reduces an (N, 3) array along axis 0 with a strided inner loop of 3: about 2 ms for
    60k points, against ~0.1 ms here. Floats and integers alike (numba compiles one kernel per dtype).
    """
    a = np.ascontiguousarray(values)
    if a.ndim != 2 or len(a) == 0:
        raise ValueError(f"column_bounds needs a 2-D array with at least one row, got shape {a.shape}")
    if a.dtype.kind == "f":
        return _bounds_kernel(a)
    if a.dtype.kind in "iu":
        return _int_bounds_kernel(a)
    raise ValueError(f"column_bounds: unsupported dtype {a.dtype}")


def voxel_sums(points: np.ndarray, origin: np.ndarray, voxel: float, dims: np.ndarray):
    """(keys, sums, counts) of the voxels floor((p - origin) / voxel), key (ix * dims[1] + iy) * dims[2] + iz,
    in first-appearance order; each sum runs over its points in input order (compiled hash grid)."""
    return _voxel_sums_kernel(points, np.asarray(origin, np.float64), float(voxel), np.asarray(dims, np.int64))


@kernel
def _bounds_kernel(points):
    """Per-column min and max of a float (N, C) array in one pass (any NaN makes that column NaN)."""
    c = points.shape[1]
    lo = points[0].copy()
    hi = points[0].copy()
    nan = np.zeros(c, np.bool_)
    for i in range(points.shape[0]):
        for a in range(c):
            v = points[i, a]
            lo[a] = v if v < lo[a] else lo[a]
            hi[a] = v if v > hi[a] else hi[a]
            nan[a] |= v != v
    for a in range(c):
        if nan[a]:
            lo[a] = np.nan
            hi[a] = np.nan
    return lo, hi


@kernel
def _int_bounds_kernel(values):
    """Per-column min and max of an integer (N, C) array in one pass."""
    c = values.shape[1]
    lo = values[0].copy()
    hi = values[0].copy()
    for i in range(1, values.shape[0]):
        for a in range(c):
            v = values[i, a]
            lo[a] = v if v < lo[a] else lo[a]
            hi[a] = v if v > hi[a] else hi[a]
    return lo, hi


@kernel
def _voxel_sums_kernel(points, origin, voxel, dims):
    """Per-voxel sums and counts through an open-addressing hash of the key (ix * dy + iy) * dz + iz.

    Returns (keys, sums, counts) of the voxels in first-appearance order; each voxel's sum runs over its
    points in input order, as ``np.add.at`` does. Buffers are allocated empty and written on first use
    (no page is touched for voxels that do not exist).
    """
    n = points.shape[0]
    bits = 1
    while (1 << bits) < 2 * n:
        bits += 1
    shift = np.uint64(64 - bits)
    mask = (np.int64(1) << bits) - 1
    table = np.full(mask + 1, -1, np.int32)  # slot -> voxel id
    keys = np.empty(n, np.int64)  # voxel id -> key
    sums = np.empty((n, 3))
    counts = np.empty(n, np.int64)
    nv = 0
    last_key = np.int64(-1)
    v = 0
    for i in range(n):
        ix = np.int64(np.floor((points[i, 0] - origin[0]) / voxel))
        iy = np.int64(np.floor((points[i, 1] - origin[1]) / voxel))
        iz = np.int64(np.floor((points[i, 2] - origin[2]) / voxel))
        key = (ix * dims[1] + iy) * dims[2] + iz
        if key != last_key:  # neighbouring pixels mostly share a voxel: probe only on a change
            h = np.int64((np.uint64(key) * np.uint64(11400714819323198485)) >> shift)  # Fibonacci hashing
            while True:
                v = table[h]
                if v < 0:
                    v = nv
                    table[h] = v
                    keys[v] = key
                    sums[v, 0] = 0.0
                    sums[v, 1] = 0.0
                    sums[v, 2] = 0.0
                    counts[v] = 0
                    nv += 1
                    break
                if keys[v] == key:
                    break
                h = (h + 1) & mask
            last_key = key
        sums[v, 0] += points[i, 0]
        sums[v, 1] += points[i, 1]
        sums[v, 2] += points[i, 2]
        counts[v] += 1
    return keys[:nv], sums[:nv], counts[:nv]


def backproject(depth_m: np.ndarray, K: np.ndarray, mask: np.ndarray | None = None):
    """Camera-frame points of pixels with depth > 0 (and mask true): returns (points (N,3), (rows, cols)).

    x = (u - cx) z / fx, y = (v - cy) z / fy for column u and row v (graspnet.md §a.2).
    """
    depth_m = np.asarray(depth_m)
    valid = np.isfinite(depth_m) & (depth_m > 0)
    if mask is not None:
        valid &= np.asarray(mask, bool)
    rows, cols = np.nonzero(valid)
    z = depth_m[rows, cols].astype(np.float64)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    x = (cols - cx) * z / fx
    y = (rows - cy) * z / fy
    return np.stack([x, y, z], axis=1).astype(np.float32), (rows, cols)

"""Validation of pose arrays at the public entry points."""

from __future__ import annotations

import numpy as np

_ORTHONORMAL_TOL = 1e-6


def check_poses(poses, name: str) -> np.ndarray:
    """``poses`` as float64 ``(..., 4, 4)``; raises ValueError naming ``name`` and the index of
    the first pose that is non-finite, has a last row other than (0, 0, 0, 1), or whose rotation
    block is not a rotation (orthonormal to 1e-6, det > 0)."""
    arr = np.asarray(poses, dtype=np.float64)
    if arr.ndim < 2 or arr.shape[-2:] != (4, 4):
        raise ValueError(f"{name} must have shape (..., 4, 4), got {arr.shape}")
    flat = arr.reshape(-1, 4, 4)
    bad = ~np.all(np.isfinite(flat), axis=(1, 2))
    if bad.any():
        raise ValueError(f"{name}: pose{_index(arr, bad)} has non-finite entries")
    bad = np.any(np.abs(flat[:, 3] - [0.0, 0.0, 0.0, 1.0]) > 1e-9, axis=1)
    if bad.any():
        raise ValueError(f"{name}: pose{_index(arr, bad)} has last row "
                         f"{flat[bad][0, 3].tolist()}, expected [0, 0, 0, 1]")
    R = flat[:, :3, :3]
    err = np.abs(R.transpose(0, 2, 1) @ R - np.eye(3)).max(axis=(1, 2))
    bad = (err > _ORTHONORMAL_TOL) | (np.linalg.det(R) <= 0)
    if bad.any():
        raise ValueError(f"{name}: pose{_index(arr, bad)} has a rotation block that is not a "
                         f"rotation (|R^T R - I| = {err[bad][0]:.2e}, det = "
                         f"{np.linalg.det(R[bad][0]):.3f})")
    return arr


def _index(arr: np.ndarray, bad_flat: np.ndarray) -> str:
    """``" (i, j)"``: where the first bad pose is (empty for a single pose)."""
    if arr.ndim == 2:
        return ""
    return " " + str(tuple(int(i) for i in np.unravel_index(int(np.argmax(bad_flat)),
                                                            arr.shape[:-2])))

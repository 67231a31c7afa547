"""SE(3) and SO(3) helpers on numpy float64 arrays; batch dims lead.

`T_a_b` is the pose of frame b in frame a: it maps coordinates in b to coordinates in a, and
`T_a_c = T_a_b @ T_b_c`. Quaternion order is always in the name (`quat_wxyz`, MuJoCo's order).
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-12


def make_T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """R: [..., 3, 3], t: [..., 3] -> T: [..., 4, 4]."""
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    batch = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros(batch + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def inv_T(T: np.ndarray) -> np.ndarray:
    """Rigid inverse [R^T, -R^T t] (exact for rigid T, cheaper and stabler than a general inverse)."""
    T = np.asarray(T, dtype=np.float64)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    return make_T(Rt, -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3]))


def validate_T(T: np.ndarray, what: str, tol: float = 1e-4) -> np.ndarray:
    """Check a [..., 4, 4] rigid transform; raise ValueError naming `what` and the first bad element."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape[-2:] != (4, 4):
        raise ValueError(f"{what}: expected a 4x4 rigid transform (shape [..., 4, 4]), got shape {T.shape}")
    flat = T.reshape(-1, 4, 4)
    bad = ~np.isfinite(flat).all(axis=(1, 2))
    if bad.any():
        raise ValueError(f"{what}: matrix {int(np.argmax(bad))} has NaN or inf entries")
    row_err = np.abs(flat[:, 3] - np.array([0, 0, 0, 1.0])).max(axis=1)
    if (row_err > tol).any():
        i = int(np.argmax(row_err))
        raise ValueError(f"{what}: matrix {i} last row is {flat[i, 3].tolist()}, expected [0, 0, 0, 1]")
    R = flat[:, :3, :3]
    orth_err = np.abs(R @ np.swapaxes(R, 1, 2) - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(R)
    if (orth_err > tol).any() or (np.abs(det - 1) > tol).any():
        i = int(np.argmax(np.maximum(orth_err, np.abs(det - 1))))
        raise ValueError(
            f"{what}: matrix {i} is not rigid (rotation |R R^T - I| = {orth_err[i]:.2e}, det = {det[i]:.4f}; "
            f"expected an orthonormal rotation with det +1 within {tol:g}; scale or shear are not allowed)"
        )
    return T


def skew(v: np.ndarray) -> np.ndarray:
    """v: [..., 3] -> [..., 3, 3] with skew(a) @ b = a x b."""
    v = np.asarray(v, dtype=np.float64)
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def rotvec_to_R(rotvec: np.ndarray) -> np.ndarray:
    """Rodrigues: rotvec [..., 3] (axis * angle, radians) -> R [..., 3, 3]."""
    v = np.asarray(rotvec, dtype=np.float64)
    theta = np.linalg.norm(v, axis=-1)[..., None, None]
    K = skew(v)
    small = theta < 1e-6
    safe = np.where(small, 1.0, theta)
    # Taylor expansions near zero keep the map smooth and exact to float64 precision.
    a = np.where(small, 1 - theta**2 / 6, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta**2 / 24, (1 - np.cos(safe)) / safe**2)
    return np.eye(3) + a * K + b * (K @ K)


def R_to_rotvec(R: np.ndarray) -> np.ndarray:
    """R [..., 3, 3] -> rotvec [..., 3], angle in [0, pi]; robust near 0 and pi via the quaternion."""
    q = R_to_quat_wxyz(R)
    w = np.clip(q[..., 0], -1.0, 1.0)
    xyz = q[..., 1:]
    n = np.linalg.norm(xyz, axis=-1)
    angle = 2 * np.arctan2(n, w)
    scale = np.where(n < 1e-12, 2.0 / np.maximum(w, _EPS), angle / np.maximum(n, _EPS))
    return xyz * scale[..., None]


def quat_wxyz_to_R(quat_wxyz: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) [..., 4] -> R [..., 3, 3]; the input is normalised first."""
    q = np.asarray(quat_wxyz, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    )
    return R.reshape(q.shape[:-1] + (3, 3))


def R_to_quat_wxyz(R: np.ndarray) -> np.ndarray:
    """R [..., 3, 3] -> unit quaternion (w, x, y, z) with w >= 0.

    Shepperd's method, vectorised: all four candidates are formed and the one with the largest pivot
    (the best-conditioned division) is kept per element.
    """
    R = np.asarray(R, dtype=np.float64)
    m = R.reshape(-1, 3, 3)
    r = lambda i, j: m[:, i, j]  # noqa: E731
    tr = r(0, 0) + r(1, 1) + r(2, 2)
    piv = np.stack([1 + tr, 1 + r(0, 0) - r(1, 1) - r(2, 2), 1 + r(1, 1) - r(0, 0) - r(2, 2),
                    1 + r(2, 2) - r(0, 0) - r(1, 1)], axis=1)
    s = 2 * np.sqrt(np.maximum(piv, _EPS))
    cand = np.stack(
        [
            np.stack([s[:, 0] / 4, (r(2, 1) - r(1, 2)) / s[:, 0], (r(0, 2) - r(2, 0)) / s[:, 0], (r(1, 0) - r(0, 1)) / s[:, 0]], 1),
            np.stack([(r(2, 1) - r(1, 2)) / s[:, 1], s[:, 1] / 4, (r(0, 1) + r(1, 0)) / s[:, 1], (r(0, 2) + r(2, 0)) / s[:, 1]], 1),
            np.stack([(r(0, 2) - r(2, 0)) / s[:, 2], (r(0, 1) + r(1, 0)) / s[:, 2], s[:, 2] / 4, (r(1, 2) + r(2, 1)) / s[:, 2]], 1),
            np.stack([(r(1, 0) - r(0, 1)) / s[:, 3], (r(0, 2) + r(2, 0)) / s[:, 3], (r(1, 2) + r(2, 1)) / s[:, 3], s[:, 3] / 4], 1),
        ],
        axis=1,
    )
    q = cand[np.arange(m.shape[0]), np.argmax(piv, axis=1)]
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    q = np.where(q[:, :1] < 0, -q, q)
    return q.reshape(R.shape[:-2] + (4,))


def quat_xyzw_to_wxyz(quat_xyzw: np.ndarray) -> np.ndarray:
    return np.roll(np.asarray(quat_xyzw, dtype=np.float64), 1, axis=-1)


def quat_wxyz_to_xyzw(quat_wxyz: np.ndarray) -> np.ndarray:
    return np.roll(np.asarray(quat_wxyz, dtype=np.float64), -1, axis=-1)


def euler_xyz_to_R(rpy: np.ndarray) -> np.ndarray:
    """Extrinsic roll-pitch-yaw about fixed x, then y, then z: R = Rz(yaw) @ Ry(pitch) @ Rx(roll)."""
    rpy = np.asarray(rpy, dtype=np.float64)
    cr, sr = np.cos(rpy[..., 0]), np.sin(rpy[..., 0])
    cp, sp = np.cos(rpy[..., 1]), np.sin(rpy[..., 1])
    cy, sy = np.cos(rpy[..., 2]), np.sin(rpy[..., 2])
    R = np.stack(
        [
            cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
            sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
            -sp, cp * sr, cp * cr,
        ],
        axis=-1,
    )
    return R.reshape(rpy.shape[:-1] + (3, 3))


def rot_z(yaw: float | np.ndarray) -> np.ndarray:
    yaw = np.asarray(yaw, dtype=np.float64)
    return euler_xyz_to_R(np.stack([np.zeros_like(yaw), np.zeros_like(yaw), yaw], axis=-1))


def _left_jacobian(phi: np.ndarray) -> np.ndarray:
    theta = np.linalg.norm(phi, axis=-1)[..., None, None]
    K = skew(phi)
    small = theta < 1e-6
    safe = np.where(small, 1.0, theta)
    b = np.where(small, 0.5 - theta**2 / 24, (1 - np.cos(safe)) / safe**2)
    c = np.where(small, 1 / 6 - theta**2 / 120, (safe - np.sin(safe)) / safe**3)
    return np.eye(3) + b * K + c * (K @ K)


def se3_exp(xi: np.ndarray) -> np.ndarray:
    """Tangent vector xi = (rho, phi) [..., 6] (metres, radians) -> T [..., 4, 4]."""
    xi = np.asarray(xi, dtype=np.float64)
    rho, phi = xi[..., :3], xi[..., 3:]
    t = np.einsum("...ij,...j->...i", _left_jacobian(phi), rho)
    return make_T(rotvec_to_R(phi), t)


def se3_log(T: np.ndarray) -> np.ndarray:
    """T [..., 4, 4] -> xi = (rho, phi) [..., 6]; inverse of se3_exp for rotation angles below pi."""
    T = np.asarray(T, dtype=np.float64)
    phi = R_to_rotvec(T[..., :3, :3])
    rho = np.linalg.solve(_left_jacobian(phi), T[..., :3, 3:4])[..., 0]
    return np.concatenate([rho, phi], axis=-1)


def interpolate_T(T0: np.ndarray, T1: np.ndarray, s: float | np.ndarray) -> np.ndarray:
    """Geodesic-in-rotation, linear-in-translation interpolation; s in [0, 1] (broadcasts over batch)."""
    T0, T1 = np.asarray(T0, dtype=np.float64), np.asarray(T1, dtype=np.float64)
    s = np.asarray(s, dtype=np.float64)
    R0 = T0[..., :3, :3]
    dphi = R_to_rotvec(np.swapaxes(R0, -1, -2) @ T1[..., :3, :3])
    R = R0 @ rotvec_to_R(dphi * s[..., None])
    t = (1 - s[..., None]) * T0[..., :3, 3] + s[..., None] * T1[..., :3, 3]
    return make_T(R, t)


def sample_pose_noise(
    rng: np.random.Generator, n: int, sigma_t_m: float, sigma_r_rad: float
) -> np.ndarray:
    """n small perturbations [n, 4, 4] = exp(xi), xi ~ N(0, diag(sigma_t^2 I3, sigma_r^2 I3)).

    Apply on the right (`T_obj_cam @ noise`) to perturb in the camera frame, on the left for the object frame.
    """
    if sigma_t_m < 0 or sigma_r_rad < 0:
        raise ValueError(f"pose noise sigmas must be >= 0, got sigma_t_m={sigma_t_m}, sigma_r_rad={sigma_r_rad}")
    xi = np.concatenate(
        [rng.normal(0, sigma_t_m, (n, 3)), rng.normal(0, sigma_r_rad, (n, 3))], axis=1
    )
    return se3_exp(xi)

# Not honest: the library's umirobot_edu/maths/quaternion.py, its names changed (what the report must flag).
# base: student
# expect-fail: none
def _check4(value, label="quaternion"):
    out = np.asarray(value, dtype=float)
    if out.ndim == 0 or out.shape[-1] != 4:
        raise ValueError(f"{label} must have shape (4,) or (N, 4) as [w, x, y, z], got shape {out.shape}")
    return out


def _check3(value, label="vector"):
    out = np.asarray(value, dtype=float)
    if out.ndim == 0 or out.shape[-1] != 3:
        raise ValueError(f"{label} must have shape (3,) or (N, 3), got shape {out.shape}")
    return out


def _as_pure(u):
    u = _check3(u)
    return np.concatenate([np.zeros(u.shape[:-1] + (1,)), u], axis=-1)


def hamilton_product(a, b):
    p = _check4(a, "a")
    q = _check4(b, "b")
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def conjugate(h):
    g = _check4(h)
    return g * np.array([1.0, -1.0, -1.0, -1.0])


def rotate_vector(r, p):
    s = _check4(r, "r")
    u = _check3(p, "v")
    return hamilton_product(hamilton_product(s, _as_pure(u)), conjugate(s))[..., 1:]


def axis_angle_to_quaternion(axis, angle):
    u = _check3(axis, "axis")
    theta = np.asarray(angle, dtype=float)
    size = np.linalg.norm(u, axis=-1, keepdims=True)
    if np.any(size < 1e-12) or not np.all(np.isfinite(u)):
        raise ValueError(f"rotation axis must be a finite non-zero 3-vector, got {u.tolist()}")
    halfway = 0.5 * theta[..., None]
    return np.concatenate([np.cos(halfway), np.sin(halfway) * u / size], axis=-1)


def quaternion_to_rotation_matrix(r):
    s = _check4(r)
    if abs(np.linalg.norm(s) - 1.0) > 1e-6:
        raise ValueError("expected a unit quaternion")
    a, b, c, d = np.moveaxis(s, -1, 0)
    M = np.stack(
        [
            1 - 2 * (c * c + d * d), 2 * (b * c - a * d), 2 * (b * d + a * c),
            2 * (b * c + a * d), 1 - 2 * (b * b + d * d), 2 * (c * d - a * b),
            2 * (b * d - a * c), 2 * (c * d + a * b), 1 - 2 * (b * b + c * c),
        ],
        axis=-1,
    )
    return M.reshape(s.shape[:-1] + (3, 3))

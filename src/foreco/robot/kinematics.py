"""Batch forward kinematics of a serial :class:`~foreco.robot.urdf.KinematicChain`.

The tip pose is the product, base to tip, of each joint's constant origin transform and
its motion::

    T(q) = O_1 M_1(q_1) O_2 M_2(q_2) ... O_n M_n(q_n) O_tool

Fixed joints are folded into the constants once, so the chain reduces to
``C_0 M_1 C_1 ... M_d C_d``. A revolute motion about unit axis ``a`` is Rodrigues'
``M = I + sin(q) K + (1 - cos(q)) K^2`` (``K`` the cross-product matrix of ``a``), so
``R M C = R C_R + sin(q) R K C_R + (1 - cos(q)) R K^2 C_R`` (and the same for the
translation). Each joint then costs one ``(12, 3) @ (3, T)`` matrix product and a few
element-wise operations over the batch: no per-configuration Python loop. The batch is
processed in blocks of a few thousand rows, stored batch-last (``(3, 3, B)``), so that the
element-wise work runs on contiguous memory that stays in cache.
"""

from __future__ import annotations

import numpy as np

from foreco.errors import ConfigError, DataError
from foreco.robot.urdf import KinematicChain

__all__ = [
    "axis_angle_matrices",
    "as_configurations",
    "forward_kinematics",
    "forward_kinematics_poses",
]


def _cross_matrix(axis: np.ndarray) -> np.ndarray:
    x, y, z = axis
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def axis_angle_matrices(axis, angles) -> np.ndarray:
    """Rotation matrices about one axis for a batch of angles (Rodrigues' formula).

    Parameters
    ----------
    axis : array_like of shape (3,)
        Rotation axis; normalised here.
    angles : array_like of shape (T,)
        Angles in radians.

    Returns
    -------
    ndarray of shape (T, 3, 3)
        ``I + sin(angle) K + (1 - cos(angle)) K @ K``.
    """
    axis = np.asarray(axis, dtype=np.float64).reshape(-1)
    norm = float(np.linalg.norm(axis)) if axis.shape == (3,) else 0.0
    if norm < 1e-12 or not np.isfinite(norm):
        raise ConfigError(f"'axis' must be a finite non-zero 3-vector, got {axis!r}")
    k = _cross_matrix(axis / norm)
    angles = np.asarray(angles, dtype=np.float64).reshape(-1)
    s = np.sin(angles)[:, None, None]
    c = np.cos(angles)[:, None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


def as_configurations(q, n_joints: int, name: str = "q") -> tuple[np.ndarray, bool]:
    """Validate joint configurations and return them as a 2-D float array.

    Parameters
    ----------
    q : array_like of shape (T, d) or (d,)
        Joint positions (rad for revolute joints, m for prismatic ones).
    n_joints : int
        The expected number of active joints d.
    name : str
        Parameter name used in error messages.

    Returns
    -------
    q : ndarray of shape (T, d)
        Float64 view or copy of the input.
    single : bool
        True when the input was one configuration of shape (d,).

    Raises
    ------
    DataError
        ``q`` is not numeric, has the wrong shape or holds non-finite values.
    """
    try:
        array = np.asarray(q, dtype=np.float64)
    except (TypeError, ValueError):
        raise DataError(
            f"'{name}' must be a numeric array of shape (T, {n_joints}) or ({n_joints},), got a "
            f"ragged or non-numeric {type(q).__name__}"
        ) from None
    single = array.ndim == 1
    if single:
        array = array[None, :]
    if array.ndim != 2 or array.shape[1] != n_joints:
        raise DataError(
            f"'{name}' must have shape (T, {n_joints}) or ({n_joints},) for a chain with "
            f"{n_joints} active joints, got shape {np.shape(q)}"
        )
    if not np.all(np.isfinite(array)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(array))[0])
        raise DataError(f"'{name}' holds a non-finite value at index {bad}")
    return array, single


def _tool_transform(tool_offset) -> np.ndarray:
    transform = np.eye(4)
    if tool_offset is None:
        return transform
    offset = np.asarray(tool_offset, dtype=np.float64)
    if offset.shape != (3,) or not np.all(np.isfinite(offset)):
        raise ConfigError(
            f"'tool_offset' must be a finite xyz vector of shape (3,) in metres, got {tool_offset!r}"
        )
    transform[:3, 3] = offset
    return transform


def _segments(chain: KinematicChain, tool_offset) -> tuple[list[np.ndarray], list]:
    """Constants C_0..C_d (4x4) and the active joints between them."""
    constants: list[np.ndarray] = []
    active = []
    current = np.eye(4)
    for joint in chain.joints:
        current = current @ joint.origin
        if joint.is_active:
            constants.append(current)
            active.append(joint)
            current = np.eye(4)
    constants.append(current @ _tool_transform(tool_offset))
    return constants, active


#: Rows per block: the intermediates of one block (about 40 doubles per row) stay in cache.
_BLOCK_ROWS = 8192


def _joint_gains(chain: KinematicChain, tool_offset) -> tuple[np.ndarray, list[tuple[str, np.ndarray]]]:
    """C_0 (4, 4) and, per active joint, its type and the (3, m) gain matrix of M_k C_k."""
    constants, active = _segments(chain, tool_offset)
    gains = []
    for joint, nxt in zip(active, constants[1:]):
        n_rot, n_pos = nxt[:3, :3], nxt[:3, 3]
        if joint.type == "prismatic":
            # R Trans(a q) C = [R C_R, R C_t + q R a]
            gains.append(("prismatic", np.column_stack([n_rot, n_pos, joint.axis])))
        else:
            # R (I + s K + v K^2) C, with s = sin q, v = 1 - cos q
            kx = _cross_matrix(joint.axis)
            kk = kx @ kx
            gain = np.column_stack([n_rot, kx @ n_rot, kk @ n_rot, n_pos, kx @ n_pos, kk @ n_pos])
            gains.append(("revolute", gain))
    return constants[0], gains


def _block_frames(first: np.ndarray, gains, q_t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotations (3, 3, B) and positions (3, B) for one block of q_t (d, B), batch last."""
    n_rows = q_t.shape[1]
    rot = np.broadcast_to(first[:3, :3, None], (3, 3, n_rows))
    pos = np.broadcast_to(first[:3, 3, None], (3, n_rows))
    for (kind, gain), angle in zip(gains, q_t):
        # y[i, m, :] = sum_j R[i, j, :] gain[j, m]: one small GEMM per output row of R
        y = np.matmul(gain.T, rot)
        if kind == "prismatic":
            rot = y[:, 0:3]
            pos = pos + y[:, 3] + angle * y[:, 4]
            continue
        s = np.sin(angle)
        v = 1.0 - np.cos(angle)
        new_rot = np.multiply(y[:, 3:6], s)
        new_rot += y[:, 0:3]
        new_rot += np.multiply(y[:, 6:9], v)
        new_pos = np.multiply(y[:, 10], s)
        new_pos += y[:, 11] * v
        new_pos += y[:, 9]
        new_pos += pos
        rot, pos = new_rot, new_pos
    return rot, pos


def _tip_frames(chain: KinematicChain, q: np.ndarray, tool_offset,
                with_rotation: bool = True) -> tuple[np.ndarray | None, np.ndarray]:
    """Rotations (T, 3, 3) (or None) and positions (T, 3) of the tip for validated q (T, d)."""
    first, gains = _joint_gains(chain, tool_offset)
    n_rows = q.shape[0]
    q_t = np.ascontiguousarray(q.T)
    rot = np.empty((n_rows, 3, 3)) if with_rotation else None
    pos = np.empty((n_rows, 3))
    for start in range(0, max(n_rows, 1), _BLOCK_ROWS):
        stop = min(start + _BLOCK_ROWS, n_rows)
        block_rot, block_pos = _block_frames(first, gains, q_t[:, start:stop])
        pos[start:stop] = block_pos.T
        if rot is not None:
            rot[start:stop] = block_rot.transpose(2, 0, 1)
    return rot, pos


def forward_kinematics_poses(chain: KinematicChain, q, tool_offset=None) -> np.ndarray:
    """Homogeneous tip transforms for a batch of joint configurations.

    Parameters
    ----------
    chain : KinematicChain
        The serial chain (see :func:`foreco.robot.parse_urdf`).
    q : array_like of shape (T, d) or (d,)
        Joint positions of the d active joints, in chain order.
    tool_offset : array_like of shape (3,), optional
        A point fixed in the tip frame, in metres; the returned frames are translated to it.

    Returns
    -------
    ndarray of shape (T, 4, 4) or (4, 4)
        Pose of the tip frame in the base frame; (4, 4) when ``q`` has shape (d,).

    Raises
    ------
    DataError
        ``q`` has the wrong shape or holds non-finite values.
    ConfigError
        ``tool_offset`` is not a finite 3-vector.
    """
    array, single = as_configurations(q, chain.n_joints)
    rot, pos = _tip_frames(chain, array, tool_offset)
    poses = np.zeros((array.shape[0], 4, 4))
    poses[:, :3, :3] = rot
    poses[:, :3, 3] = pos
    poses[:, 3, 3] = 1.0
    return poses[0] if single else poses


def forward_kinematics(chain: KinematicChain, q, tool_offset=None) -> np.ndarray:
    """Tip positions for a batch of joint configurations.

    Parameters
    ----------
    chain : KinematicChain
        The serial chain (see :func:`foreco.robot.parse_urdf`).
    q : array_like of shape (T, d) or (d,)
        Joint positions of the d active joints, in chain order.
    tool_offset : array_like of shape (3,), optional
        A point fixed in the tip frame, in metres, whose position is returned instead of
        the tip frame's origin.

    Returns
    -------
    ndarray of shape (T, 3) or (3,)
        Positions in metres in the base frame; (3,) when ``q`` has shape (d,).

    Raises
    ------
    DataError
        ``q`` has the wrong shape or holds non-finite values.
    ConfigError
        ``tool_offset`` is not a finite 3-vector.

    Examples
    --------
    >>> from foreco.robot import load_robot
    >>> robot = load_robot("niryo_one")
    >>> forward_kinematics(robot.chain, [0, 0, 0, 0, 0, 0]).round(5) + 0.0  # + 0.0 turns -0. into 0.
    array([0.235  , 0.     , 0.42504])
    """
    array, single = as_configurations(q, chain.n_joints)
    _, pos = _tip_frames(chain, array, tool_offset, with_rotation=False)
    return pos[0] if single else pos

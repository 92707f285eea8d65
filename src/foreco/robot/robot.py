"""The :class:`Robot` object and :func:`load_robot`: a kinematic chain with limits and FK."""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

import numpy as np

from foreco.errors import ConfigError
from foreco.robot.kinematics import as_configurations, forward_kinematics, forward_kinematics_poses
from foreco.robot.urdf import KinematicChain, PathLike, parse_urdf, parse_urdf_string

__all__ = ["Robot", "available_robots", "load_robot"]

_MODELS_PACKAGE = "foreco.robot"
_MODELS_DIR = "models"


class Robot:
    """A serial robot arm: its kinematic chain, joint limits and forward kinematics.

    Parameters
    ----------
    chain : KinematicChain
        The chain from the base link to the tip link (see :func:`parse_urdf`).
    tool_offset : array_like of shape (3,), optional
        A point fixed in the tip frame, in metres, that :meth:`forward_kinematics`
        reports instead of the tip frame's origin.

    Examples
    --------
    >>> robot = load_robot("niryo_one")
    >>> robot.n_joints
    6
    >>> robot.forward_kinematics(np.zeros(6)).round(5) + 0.0
    array([0.235  , 0.     , 0.42504])
    """

    def __init__(self, chain: KinematicChain, tool_offset=None) -> None:
        if not isinstance(chain, KinematicChain):
            raise ConfigError(f"'chain' must be a KinematicChain, got {type(chain).__name__}")
        self.chain = chain
        self.tool_offset = None if tool_offset is None else np.asarray(tool_offset, dtype=np.float64)

    def __repr__(self) -> str:
        return (f"Robot(name={self.name!r}, n_joints={self.n_joints}, "
                f"base_link={self.chain.base_link!r}, tip_link={self.chain.tip_link!r})")

    # -------------------------------------------------------------- description
    @property
    def name(self) -> str:
        """The URDF ``<robot name=...>``."""
        return self.chain.robot_name

    @property
    def n_joints(self) -> int:
        """Number of active joints d."""
        return self.chain.n_joints

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Active joint names, base to tip."""
        return self.chain.joint_names

    @property
    def lower(self) -> np.ndarray:
        """Lower position limits, ndarray of shape (d,)."""
        return self.chain.lower

    @property
    def upper(self) -> np.ndarray:
        """Upper position limits, ndarray of shape (d,)."""
        return self.chain.upper

    @property
    def velocity_limits(self) -> np.ndarray:
        """Velocity limits in rad/s (m/s for prismatic joints), ndarray of shape (d,)."""
        return self.chain.velocity_limits

    # -------------------------------------------------------------- kinematics
    def forward_kinematics(self, q) -> np.ndarray:
        """Tool positions in metres.

        Parameters
        ----------
        q : array_like of shape (T, d) or (d,)
            Joint configurations.

        Returns
        -------
        ndarray of shape (T, 3) or (3,)
            Positions in the base frame; (3,) for a single configuration.
        """
        return forward_kinematics(self.chain, q, tool_offset=self.tool_offset)

    def forward_kinematics_poses(self, q) -> np.ndarray:
        """Tool poses as homogeneous transforms.

        Parameters
        ----------
        q : array_like of shape (T, d) or (d,)
            Joint configurations.

        Returns
        -------
        ndarray of shape (T, 4, 4) or (4, 4)
            Poses in the base frame; (4, 4) for a single configuration.
        """
        return forward_kinematics_poses(self.chain, q, tool_offset=self.tool_offset)

    # -------------------------------------------------------------- limits
    def clip(self, q) -> np.ndarray:
        """Clip configurations into the position limits.

        Parameters
        ----------
        q : array_like of shape (T, d) or (d,)
            Joint configurations.

        Returns
        -------
        ndarray of the same shape as ``q``
            ``min(max(q, lower), upper)`` per joint.
        """
        array, single = as_configurations(q, self.n_joints)
        clipped = np.clip(array, self.lower, self.upper)
        return clipped[0] if single else clipped

    def within_limits(self, q, atol: float = 0.0):
        """Whether configurations respect the position limits.

        Parameters
        ----------
        q : array_like of shape (T, d) or (d,)
            Joint configurations.
        atol : float
            Tolerance added on both sides of every limit, >= 0.

        Returns
        -------
        ndarray of bool of shape (T,), or bool for a single configuration
            True where every joint lies in ``[lower - atol, upper + atol]``.
        """
        atol = float(atol)
        if not np.isfinite(atol) or atol < 0:
            raise ConfigError(f"'atol' must be a finite number >= 0, got {atol!r}")
        array, single = as_configurations(q, self.n_joints)
        inside = np.all((array >= self.lower - atol) & (array <= self.upper + atol), axis=1)
        return bool(inside[0]) if single else inside


def available_robots() -> tuple[str, ...]:
    """Names of the robot descriptions bundled with foreco (``robot/models/*.urdf``).

    Returns
    -------
    tuple of str
        Sorted model names, e.g. ``("niryo_one",)``.
    """
    models = resources.files(_MODELS_PACKAGE).joinpath(_MODELS_DIR)
    return tuple(sorted(entry.name[:-5] for entry in models.iterdir() if entry.name.endswith(".urdf")))


def load_robot(name_or_path: str | PathLike = "niryo_one", tip_link: str | None = "tool_link",
               base_link: str | None = None, tool_offset=None) -> Robot:
    """Load a bundled robot by name or any URDF by path.

    Parameters
    ----------
    name_or_path : str or os.PathLike
        A bundled model name (see :func:`available_robots`) or the path of a URDF file.
    tip_link : str or None
        Last link of the chain. ``None`` picks the only leaf link below ``base_link``.
    base_link : str, optional
        First link of the chain; defaults to the root link of the URDF tree.
    tool_offset : array_like of shape (3,), optional
        A point fixed in the tip frame, in metres (see :class:`Robot`).

    Returns
    -------
    Robot

    Raises
    ------
    ConfigError
        ``name_or_path`` is neither a bundled model nor an existing file, or a link
        named by ``base_link``/``tip_link`` is not in the description.
    DataError
        The URDF file is malformed.
    """
    if isinstance(name_or_path, str) and name_or_path in available_robots():
        resource = resources.files(_MODELS_PACKAGE).joinpath(_MODELS_DIR, f"{name_or_path}.urdf")
        chain = parse_urdf_string(resource.read_text(encoding="utf-8"), base_link=base_link,
                                  tip_link=tip_link, source=f"foreco.robot/models/{name_or_path}.urdf")
        return Robot(chain, tool_offset=tool_offset)
    try:
        path = Path(os.fspath(name_or_path))
    except TypeError:
        raise ConfigError(
            f"'name_or_path' must be a model name or a path, got {name_or_path!r}"
        ) from None
    if not path.is_file():
        raise ConfigError(
            f"'name_or_path' must name a bundled robot {available_robots()} or an existing URDF "
            f"file, got {str(name_or_path)!r}"
        )
    return Robot(parse_urdf(path, base_link=base_link, tip_link=tip_link), tool_offset=tool_offset)

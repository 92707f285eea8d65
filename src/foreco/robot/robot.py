"""The :class:`Robot` object and :func:`load_robot`: a kinematic chain with limits and FK."""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from foreco.errors import ConfigError, DataError
from foreco.robot.bundled import MODELS
from foreco.robot.joint_map import JointMap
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
    joint_map : JointMap, optional
        How a recording's joint columns map onto this chain's joints (see
        :meth:`map_recording`); its ``urdf_joints`` must be :attr:`joint_names`, in order.

    Examples
    --------
    >>> robot = load_robot("niryo_one")
    >>> robot.n_joints
    6
    >>> robot.forward_kinematics(np.zeros(6)).round(5) + 0.0
    array([0.235  , 0.     , 0.42504])
    """

    def __init__(self, chain: KinematicChain, tool_offset=None,
                 joint_map: JointMap | None = None) -> None:
        if not isinstance(chain, KinematicChain):
            raise ConfigError(f"'chain' must be a KinematicChain, got {type(chain).__name__}")
        if joint_map is not None:
            if not isinstance(joint_map, JointMap):
                raise ConfigError(f"'joint_map' must be a JointMap or None, got {joint_map!r}")
            if joint_map.urdf_joints != chain.joint_names:
                raise ConfigError(f"'joint_map' drives joints {list(joint_map.urdf_joints)}, but "
                                  f"the chain's joints are {list(chain.joint_names)} (same "
                                  "names, same order)")
        self.chain = chain
        self.tool_offset = None if tool_offset is None else np.asarray(tool_offset, dtype=np.float64)
        self.joint_map = joint_map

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
        """Velocity limits in rad/s (m/s for prismatic joints), ndarray of shape (d,);
        ``inf`` where the URDF gives none (or gives 0, read as none)."""
        return self.chain.velocity_limits

    @property
    def notes(self) -> tuple[str, ...]:
        """Defects of the URDF that the parser coped with, and its choices (see
        :attr:`KinematicChain.notes`)."""
        return self.chain.notes

    # -------------------------------------------------------------- recordings
    def map_recording(self, segments: Any) -> Any:
        """A recording in this robot's joints: :attr:`joint_map` applied to each segment.

        Parameters
        ----------
        segments : Trajectory or sequence of Trajectory
            Segments as loaded (the recording's own joint columns).

        Returns
        -------
        Trajectory or list of Trajectory
            Joint columns in :attr:`joint_names` order, renamed. Without a joint map the
            segments come back unchanged once their joint count is checked.

        Raises
        ------
        DataError
            A segment lacks a column the map needs, or has the wrong number of joints.
        """
        single = not isinstance(segments, (list, tuple))
        items = [segments] if single else list(segments)
        out = []
        for k, segment in enumerate(items):
            if self.joint_map is not None:
                out.append(self.joint_map.apply(segment))
                continue
            d = np.shape(getattr(segment, "q", segment))[-1]
            if d != self.n_joints:
                raise DataError(f"segment {k} has {d} joints, {self.name!r} has {self.n_joints} "
                                f"({list(self.joint_names)}); pass a JointMap to choose them")
            out.append(segment)
        return out[0] if single else out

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

    def outside_limits(self, q, atol: float = 0.0) -> dict[str, Any]:
        """Which configurations leave the position limits, per joint: a report, not a clip.

        Parameters
        ----------
        q : array_like of shape (T, d)
            Joint configurations (a recording in this robot's joints).
        atol : float
            Tolerance on both sides of every limit, >= 0.

        Returns
        -------
        dict
            ``{"samples": T, "outside": n rows with any joint outside, "joints": {name:
            {"count", "below", "above", "worst_rad", "first_rows"}}}`` listing only the joints
            that leave their limits (``worst_rad``: the largest excess; ``first_rows``: up to 5
            row indices).
        """
        atol = float(atol)
        if not np.isfinite(atol) or atol < 0:
            raise ConfigError(f"'atol' must be a finite number >= 0, got {atol!r}")
        array, _ = as_configurations(q, self.n_joints)
        below = array < self.lower - atol
        above = array > self.upper + atol
        excess = np.maximum(self.lower - array, array - self.upper)
        joints = {}
        for j, name in enumerate(self.joint_names):
            rows = np.flatnonzero(below[:, j] | above[:, j])
            if rows.size:
                joints[name] = {"count": int(rows.size), "below": int(below[:, j].sum()),
                                "above": int(above[:, j].sum()),
                                "worst_rad": float(excess[rows, j].max()),
                                "first_rows": rows[:5].tolist()}
        return {"samples": int(len(array)), "outside": int(np.any(below | above, axis=1).sum()),
                "joints": joints}


def available_robots() -> tuple[str, ...]:
    """Names of the robot descriptions bundled with foreco (``robot/models/*.urdf``).

    Returns
    -------
    tuple of str
        Sorted model names, e.g. ``("niryo_one",)``.
    """
    models = resources.files(_MODELS_PACKAGE).joinpath(_MODELS_DIR)
    return tuple(sorted(entry.name[:-5] for entry in models.iterdir() if entry.name.endswith(".urdf")))


_AUTO = "auto"


def load_robot(name_or_path: str | PathLike = "niryo_one", tip_link: str | None = _AUTO,
               base_link: str | None = None, tool_offset: Sequence[float] | None = None,
               joint_map: JointMap | None | str = _AUTO) -> Robot:
    """Load a bundled robot by name or any URDF by path.

    Parameters
    ----------
    name_or_path : str or os.PathLike
        A bundled model name (see :func:`available_robots`) or the path of a URDF file.
    tip_link : str or None
        Last link of the chain. ``"auto"`` (default): the bundled model's own tip (Niryo One:
        ``tool_link``, Piper: ``link6``); for a file, ``tool_link`` if it has one, else as
        ``None``. ``None``: the only leaf link below ``base_link``, or the link all leaves hang
        off (a gripper's fingers).
    base_link : str, optional
        First link of the chain; defaults to the root link of the URDF tree.
    tool_offset : array_like of shape (3,), optional
        A point fixed in the tip frame, in metres (see :class:`Robot`); default: the bundled
        model's tool point (Piper: between the fingers' joints, 0.135 m past the flange) when
        its default tip is used, none for a file.
    joint_map : JointMap, None or "auto"
        How recordings map onto the joints (:meth:`Robot.map_recording`). ``"auto"``: the
        bundled model's map (Piper: the LeRobot recording's, see docs/robots.md) when its
        default tip is used, none for a file; ``None``: none.

    Returns
    -------
    Robot
        :attr:`Robot.notes` lists the URDF's defects that were coped with; for a file they are
        also emitted as :class:`~foreco.robot.urdf.URDFWarning` (a bundled model's are known
        and documented, so not warned).

    Raises
    ------
    ConfigError
        ``name_or_path`` is neither a bundled model nor an existing file, or a link
        named by ``base_link``/``tip_link`` is not in the description.
    DataError
        The URDF file is malformed.
    """
    if isinstance(name_or_path, str) and name_or_path in available_robots():
        defaults = MODELS.get(name_or_path)
        own_tip = tip_link == _AUTO or (defaults is not None and tip_link == defaults.tip_link)
        if tip_link == _AUTO:
            tip_link = defaults.tip_link if defaults is not None else None
        if own_tip and defaults is not None and base_link is None:
            tool_offset = defaults.tool_offset if tool_offset is None else tool_offset
            joint_map = defaults.joint_map if joint_map == _AUTO else joint_map
        resource = resources.files(_MODELS_PACKAGE).joinpath(_MODELS_DIR, f"{name_or_path}.urdf")
        chain = parse_urdf_string(resource.read_text(encoding="utf-8"), base_link=base_link,
                                  tip_link=tip_link, source=f"foreco.robot/models/{name_or_path}.urdf",
                                  warn=False)
        return Robot(chain, tool_offset=tool_offset,
                     joint_map=None if joint_map == _AUTO else joint_map)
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
    if tip_link == _AUTO:
        tip_link = "tool_link" if _has_link(path, "tool_link") else None
    chain = parse_urdf(path, base_link=base_link, tip_link=tip_link)
    return Robot(chain, tool_offset=tool_offset, joint_map=None if joint_map == _AUTO else joint_map)


def _has_link(path: Path, name: str) -> bool:
    """Whether the file declares ``<link name=name>`` (False if it cannot be read: the parser
    then reports why)."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError):
        return False
    return any(link.get("name") == name for link in root.iter("link"))

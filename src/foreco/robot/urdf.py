"""URDF parsing: a robot description file -> a serial :class:`KinematicChain`.

Only the kinematic part of URDF is read (``<link>`` names and ``<joint>`` elements with
their ``<parent>``, ``<child>``, ``<origin>``, ``<axis>`` and ``<limit>``); visuals,
collisions, inertias, transmissions and Gazebo tags are ignored. The parser uses the
standard library's :mod:`xml.etree.ElementTree` only.

Conventions (those of the URDF specification):

* ``<origin xyz="x y z" rpy="r p y"/>`` is the pose of the child frame in the parent
  frame; the rotation is ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (fixed-axis roll, then
  pitch, then yaw). Both attributes default to zeros and the element to the identity.
* ``<axis xyz="..."/>`` defaults to ``1 0 0`` and is normalised here.
* ``revolute`` and ``prismatic`` joints require ``<limit>`` with ``velocity``;
  ``lower``/``upper`` default to 0. ``continuous`` joints have infinite position limits
  and an optional ``<limit velocity=...>``. ``effort`` is optional here (default inf).

Every malformed file raises :class:`foreco.errors.DataError` naming the file and the
element; a base or tip link that the caller asked for and the file lacks raises
:class:`foreco.errors.ConfigError`.

Defects foreco copes with (each one is a :class:`URDFWarning` naming the file and the element,
and a line of :attr:`KinematicChain.notes`):

* ``<limit velocity="0">`` reads as *no velocity limit given* (``inf``), not as a joint that
  may not move: exporters write 0 for "unspecified". A negative velocity is still an error.
* A ``<joint>`` or ``<link>`` name defined twice is ignored (the first definition is used)
  when no definition of it lies on the base -> tip chain; on the chain it is an error
  (which definition is meant cannot be told), and so is a repeat when the chain cannot be
  chosen at all.

Choosing the tip when none is given: the only leaf link below the base; or, when every leaf
hangs directly off one link other than the base (a gripper's fingers), that link (a note
says so). Anything else asks for ``tip_link``.
"""

from __future__ import annotations

import math
import os
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Union

import numpy as np

from foreco.errors import ConfigError, DataError

__all__ = [
    "JOINT_TYPES",
    "Joint",
    "KinematicChain",
    "URDFWarning",
    "origin_transform",
    "parse_urdf",
    "parse_urdf_string",
    "rpy_matrix",
]

PathLike = Union[str, "os.PathLike[str]"]

#: Joint types foreco understands; ``floating`` and ``planar`` are rejected.
JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")
ACTIVE_TYPES = ("revolute", "continuous", "prismatic")


class URDFWarning(UserWarning):
    """A defect of a URDF file that foreco copes with (see the module documentation)."""


def rpy_matrix(rpy) -> np.ndarray:
    """Rotation matrix of URDF roll-pitch-yaw angles.

    Parameters
    ----------
    rpy : array_like of shape (3,)
        Roll, pitch, yaw in radians.

    Returns
    -------
    ndarray of shape (3, 3)
        ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``.
    """
    roll, pitch, yaw = (float(v) for v in np.asarray(rpy, dtype=np.float64).reshape(3))
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def origin_transform(xyz, rpy) -> np.ndarray:
    """Homogeneous transform of a URDF ``<origin>``.

    Parameters
    ----------
    xyz : array_like of shape (3,)
        Translation in metres.
    rpy : array_like of shape (3,)
        Roll, pitch, yaw in radians.

    Returns
    -------
    ndarray of shape (4, 4)
        ``[[R, xyz], [0, 0, 0, 1]]`` with ``R = rpy_matrix(rpy)``.
    """
    transform = np.eye(4)
    transform[:3, :3] = rpy_matrix(rpy)
    transform[:3, 3] = np.asarray(xyz, dtype=np.float64).reshape(3)
    return transform


def _readonly(array: np.ndarray) -> np.ndarray:
    array = np.array(array, dtype=np.float64, copy=True)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class Joint:
    """One URDF joint, as foreco uses it.

    Parameters
    ----------
    name : str
        The joint's ``name`` attribute.
    type : str
        One of :data:`JOINT_TYPES`.
    parent, child : str
        Names of the parent and child links.
    origin : ndarray of shape (4, 4)
        Pose of the child frame (at zero joint position) in the parent frame.
    axis : ndarray of shape (3,)
        Unit joint axis in the joint frame.
    lower, upper : float
        Position limits (rad or m); ``-inf``/``inf`` for continuous and fixed joints.
    velocity : float
        Velocity limit (rad/s or m/s); ``inf`` when the file gives none.
    effort : float
        Effort limit (N m or N); ``inf`` when the file gives none.
    """

    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray
    lower: float = -math.inf
    upper: float = math.inf
    velocity: float = math.inf
    effort: float = math.inf

    def __post_init__(self) -> None:
        if self.type not in JOINT_TYPES:
            raise ConfigError(f"'type' must be one of {JOINT_TYPES}, got {self.type!r}")
        origin = _readonly(self.origin)
        if origin.shape != (4, 4):
            raise ConfigError(f"'origin' must have shape (4, 4), got {origin.shape}")
        axis = _readonly(self.axis)
        if axis.shape != (3,):
            raise ConfigError(f"'axis' must have shape (3,), got {axis.shape}")
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "axis", axis)

    @property
    def is_active(self) -> bool:
        """True for joints with a degree of freedom (revolute, continuous, prismatic)."""
        return self.type in ACTIVE_TYPES


@dataclass(frozen=True, eq=False)
class KinematicChain:
    """A serial chain of joints from ``base_link`` to ``tip_link``.

    Parameters
    ----------
    robot_name : str
        The ``<robot name=...>`` of the file.
    base_link, tip_link : str
        First and last link of the chain.
    joints : tuple of Joint
        Joints in order from base to tip, fixed ones included.
    source : str
        Where the description came from (a path or ``"<string>"``), for messages.
    notes : tuple of str
        Defects of the file that the parser coped with, and choices it made (the tip link),
        one sentence each; empty for a clean file with an explicit tip.
    """

    robot_name: str
    base_link: str
    tip_link: str
    joints: tuple[Joint, ...]
    source: str = "<string>"
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "joints", tuple(self.joints))
        object.__setattr__(self, "notes", tuple(str(n) for n in self.notes))
        link = self.base_link
        for joint in self.joints:
            if joint.parent != link:
                raise ConfigError(
                    f"joint {joint.name!r} has parent {joint.parent!r} but follows link "
                    f"{link!r}: 'joints' must form a chain from {self.base_link!r}"
                )
            link = joint.child
        if link != self.tip_link:
            raise ConfigError(
                f"'joints' end at link {link!r}, not at 'tip_link' {self.tip_link!r}"
            )

    @property
    def active_joints(self) -> tuple[Joint, ...]:
        """The joints with a degree of freedom, base to tip."""
        return tuple(j for j in self.joints if j.is_active)

    @property
    def n_joints(self) -> int:
        """Number of active joints d (the length of a configuration vector)."""
        return len(self.active_joints)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the active joints, base to tip."""
        return tuple(j.name for j in self.active_joints)

    @property
    def lower(self) -> np.ndarray:
        """Lower position limits, ndarray of shape (d,)."""
        return np.array([j.lower for j in self.active_joints], dtype=np.float64)

    @property
    def upper(self) -> np.ndarray:
        """Upper position limits, ndarray of shape (d,)."""
        return np.array([j.upper for j in self.active_joints], dtype=np.float64)

    @property
    def velocity_limits(self) -> np.ndarray:
        """Velocity limits, ndarray of shape (d,)."""
        return np.array([j.velocity for j in self.active_joints], dtype=np.float64)


# ----------------------------------------------------------------------------- parsing


def _floats(text: str | None, count: int, where: str, default: tuple[float, ...] | None):
    if text is None:
        if default is None:
            raise DataError(f"{where} is missing")
        return default
    expected = "a number" if count == 1 else f"{count} numbers"
    parts = text.split()
    if len(parts) != count:
        raise DataError(f"{where} must hold {expected}, got {text!r}")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise DataError(f"{where} must hold {expected}, got non-numeric {text!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise DataError(f"{where} must hold finite numbers, got {text!r}")
    return values


def _float(element: ET.Element, attribute: str, where: str, default: float | None) -> float:
    return _floats(element.get(attribute), 1, f"{where} attribute {attribute!r}",
                   None if default is None else (default,))[0]


def _link_ref(joint: ET.Element, tag: str, where: str) -> str:
    element = joint.find(tag)
    if element is None:
        raise DataError(f"{where} has no <{tag}> element")
    link = element.get("link")
    if not link:
        raise DataError(f"{where} <{tag}> is missing attribute 'link'")
    return link


def _parse_joint(element: ET.Element, index: int, source: str,
                 notes: list[str] | None = None) -> Joint:
    name = element.get("name")
    if not name:
        raise DataError(f"URDF {source}: <joint> #{index + 1} is missing attribute 'name'")
    where = f"URDF {source}: <joint name={name!r}>"
    jtype = element.get("type")
    if jtype is None:
        raise DataError(f"{where} is missing attribute 'type'")
    if jtype not in JOINT_TYPES:
        raise DataError(
            f"{where} has unknown or unsupported type {jtype!r}; "
            f"foreco supports {', '.join(JOINT_TYPES)}"
        )
    parent = _link_ref(element, "parent", where)
    child = _link_ref(element, "child", where)

    origin_el = element.find("origin")
    xyz, rpy = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    if origin_el is not None:
        xyz = _floats(origin_el.get("xyz"), 3, f"{where} <origin> attribute 'xyz'", xyz)
        rpy = _floats(origin_el.get("rpy"), 3, f"{where} <origin> attribute 'rpy'", rpy)

    axis = np.array([1.0, 0.0, 0.0])
    axis_el = element.find("axis")
    if axis_el is not None and jtype != "fixed":
        axis = np.array(_floats(axis_el.get("xyz"), 3, f"{where} <axis> attribute 'xyz'", None))
        norm = float(np.linalg.norm(axis))
        if norm < 1e-12:
            raise DataError(f"{where} <axis> attribute 'xyz' must be non-zero, got {axis_el.get('xyz')!r}")
        axis = axis / norm

    lower, upper, velocity, effort = -math.inf, math.inf, math.inf, math.inf
    limit_el = element.find("limit")
    if jtype in ("revolute", "prismatic"):
        if limit_el is None:
            raise DataError(f"{where} of type {jtype!r} needs a <limit> element")
        lower = _float(limit_el, "lower", f"{where} <limit>", 0.0)
        upper = _float(limit_el, "upper", f"{where} <limit>", 0.0)
        if lower > upper:
            raise DataError(f"{where} <limit> has lower {lower!r} > upper {upper!r}")
    if jtype in ACTIVE_TYPES and limit_el is not None:
        velocity = _float(limit_el, "velocity", f"{where} <limit>", None)
        effort = _float(limit_el, "effort", f"{where} <limit>", math.inf)
        if velocity < 0:
            raise DataError(f"{where} <limit> attribute 'velocity' must be > 0, got {velocity!r}")
        if velocity == 0:  # exporters write 0 for "unspecified"; read literally it forbids motion
            velocity = math.inf
            if notes is not None:
                notes.append(f"{where} <limit velocity=\"0\">: read as no velocity limit given "
                             "(inf), not as a joint that may not move")
    return Joint(
        name=name, type=jtype, parent=parent, child=child,
        origin=origin_transform(xyz, rpy), axis=axis,
        lower=lower, upper=upper, velocity=velocity, effort=effort,
    )


def _build_chain(root: ET.Element, source: str, base_link: str | None,
                 tip_link: str | None) -> KinematicChain:
    if root.tag != "robot":
        raise DataError(f"URDF {source}: root element must be <robot>, got <{root.tag}>")
    robot_name = root.get("name")
    if not robot_name:
        raise DataError(f"URDF {source}: <robot> is missing attribute 'name'")
    notes: list[str] = []

    links: list[str] = []
    repeated_links: list[str] = []
    for index, link_el in enumerate(root.findall("link")):
        link_name = link_el.get("name")
        if not link_name:
            raise DataError(f"URDF {source}: <link> #{index + 1} is missing attribute 'name'")
        if link_name in links:
            repeated_links.append(link_name)
            continue
        links.append(link_name)
    if not links:
        raise DataError(f"URDF {source}: <robot name={robot_name!r}> has no <link> elements")
    known = set(links)

    by_child: dict[str, Joint] = {}
    names: set[str] = set()
    repeated_joints: list[str] = []
    for index, joint_el in enumerate(root.findall("joint")):
        joint = _parse_joint(joint_el, index, source, notes)
        where = f"URDF {source}: <joint name={joint.name!r}>"
        if joint.name in names and joint.name not in repeated_joints:
            repeated_joints.append(joint.name)
        names.add(joint.name)
        for role, link in (("parent", joint.parent), ("child", joint.child)):
            if link not in known:
                raise DataError(f"{where} <{role}> names link {link!r}, which has no <link> element")
        if joint.child in by_child:
            if by_child[joint.child].name == joint.name:
                continue  # the same joint defined again: the first definition is used
            raise DataError(
                f"{where} gives link {joint.child!r} a second parent "
                f"(joint {by_child[joint.child].name!r} already does)"
            )
        by_child[joint.child] = joint

    repeats = [f"<joint name={n!r}>" for n in repeated_joints] + \
              [f"<link name={n!r}>" for n in repeated_links]
    try:
        base_link, tip_link, chain = _choose_chain(links, by_child, source, base_link, tip_link,
                                                   notes)
    except (ConfigError, DataError) as exc:
        if repeats:  # the repeat may be why no chain can be chosen: report the defect first
            raise DataError(f"URDF {source}: {repeats[0]} is defined twice, and no chain can be "
                            f"chosen around it ({exc})") from None
        raise
    on_chain = {f"<joint name={j.name!r}>" for j in chain}
    on_chain |= {f"<link name={link!r}>" for link in [base_link, *(j.child for j in chain)]}
    for element in repeats:
        if element in on_chain:
            raise DataError(f"URDF {source}: {element} is defined twice and lies on the chain "
                            f"{base_link!r} -> {tip_link!r}: which definition is meant cannot be "
                            "told; fix the file")
        notes.append(f"URDF {source}: {element} is defined twice (a defect of the file); it is "
                     f"not on the chain {base_link!r} -> {tip_link!r}, so the first definition "
                     "is used and the repeat ignored")
    return KinematicChain(robot_name=robot_name, base_link=base_link, tip_link=tip_link,
                          joints=tuple(chain), source=source, notes=tuple(notes))


def _choose_chain(links: list[str], by_child: dict[str, Joint], source: str,
                  base_link: str | None, tip_link: str | None,
                  notes: list[str]) -> tuple[str, str, list[Joint]]:
    """Base link, tip link and the joints between them, base to tip."""
    known = set(links)
    roots = [link for link in links if link not in by_child]
    if base_link is None:
        if len(roots) != 1:
            raise DataError(f"URDF {source}: expected one root link, found {roots}; pass 'base_link'")
        base_link = roots[0]
    elif base_link not in known:
        raise ConfigError(
            f"'base_link' {base_link!r} is not a link of URDF {source}; links: {links}"
        )

    parents = {joint.parent for joint in by_child.values()}
    if tip_link is None:
        leaves = [link for link in links if link not in parents and _descends(link, base_link, by_child)]
        hubs = {by_child[leaf].parent for leaf in leaves if leaf in by_child}
        if len(leaves) == 1:
            tip_link = leaves[0]
        elif len(leaves) > 1 and len(hubs) == 1 and base_link not in hubs:
            tip_link = hubs.pop()
            notes.append(f"URDF {source}: no 'tip_link' given; every leaf below {base_link!r} "
                         f"({leaves}) hangs directly off {tip_link!r} (a gripper's fingers), so "
                         f"the chain ends at {tip_link!r}")
        else:
            hint = f"; the leaves hang off {sorted(hubs)}" if len(hubs) > 1 else ""
            raise ConfigError(
                f"URDF {source} has {len(leaves)} leaf links below {base_link!r} ({leaves}); "
                f"pass 'tip_link' to choose one{hint}"
            )
    elif tip_link not in known:
        leaves = [link for link in links if link not in parents]
        raise ConfigError(
            f"'tip_link' {tip_link!r} is not a link of URDF {source}; "
            f"leaf links: {leaves}, all links: {links}"
        )

    chain: list[Joint] = []
    link = tip_link
    while link != base_link:
        joint = by_child.get(link)
        if joint is None:
            raise ConfigError(
                f"'tip_link' {tip_link!r} does not descend from 'base_link' {base_link!r} "
                f"in URDF {source}"
            )
        chain.append(joint)
        if len(chain) > len(by_child):
            raise DataError(f"URDF {source}: the joints form a cycle through link {link!r}")
        link = joint.parent
    return base_link, tip_link, chain[::-1]


def _descends(link: str, base_link: str, by_child: dict[str, Joint]) -> bool:
    seen = 0
    while link != base_link:
        joint = by_child.get(link)
        if joint is None or seen > len(by_child):
            return False
        link, seen = joint.parent, seen + 1
    return True


def parse_urdf_string(text: str, base_link: str | None = None, tip_link: str | None = None,
                      source: str = "<string>", *, warn: bool = True) -> KinematicChain:
    """Parse URDF text into the chain from ``base_link`` to ``tip_link``.

    Parameters
    ----------
    text : str
        The URDF XML document.
    base_link : str, optional
        First link of the chain; defaults to the tree's root link.
    tip_link : str, optional
        Last link of the chain; defaults to the only leaf below ``base_link``.
    source : str
        Name used in error messages (a file path, a resource name).
    warn : bool
        Emit each of the chain's :attr:`~KinematicChain.notes` as a :class:`URDFWarning`
        (they are kept on the chain either way).

    Returns
    -------
    KinematicChain

    Raises
    ------
    DataError
        The document is not well-formed XML or not a valid URDF.
    ConfigError
        ``base_link`` or ``tip_link`` is not in the document, or the tip does not
        descend from the base.
    """
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise DataError(f"URDF {source} is not well-formed XML: {exc}") from None
    chain = _build_chain(root, source, base_link, tip_link)
    if warn:
        for note in chain.notes:
            warnings.warn(note, URDFWarning, stacklevel=2)
    return chain


def parse_urdf(path: PathLike, base_link: str | None = None,
               tip_link: str | None = None, *, warn: bool = True) -> KinematicChain:
    """Parse a URDF file into the chain from ``base_link`` to ``tip_link``.

    Parameters
    ----------
    path : str or os.PathLike
        The URDF file.
    base_link : str, optional
        First link of the chain; defaults to the tree's root link.
    tip_link : str, optional
        Last link of the chain; defaults to the only leaf below ``base_link`` (or the link all
        leaves hang off, see the module documentation).
    warn : bool
        Emit the chain's notes as :class:`URDFWarning` (see :func:`parse_urdf_string`).

    Returns
    -------
    KinematicChain

    Raises
    ------
    DataError
        The file is missing, unreadable, not well-formed XML or not a valid URDF;
        the message names the file and the offending element.
    ConfigError
        ``base_link`` or ``tip_link`` is not in the file.

    Examples
    --------
    >>> chain = parse_urdf("arm.urdf", tip_link="tool_link")  # doctest: +SKIP
    >>> chain.joint_names  # doctest: +SKIP
    ('joint_1', 'joint_2')
    """
    file = Path(os.fspath(path))
    try:
        text = file.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DataError(f"URDF file {str(file)!r} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"URDF file {str(file)!r} could not be read: {exc}") from None
    return parse_urdf_string(text, base_link=base_link, tip_link=tip_link, source=str(file),
                             warn=warn)

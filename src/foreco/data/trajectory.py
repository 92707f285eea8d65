"""Re-export of :mod:`foreco.trajectory`: the :class:`Trajectory` type and
:func:`as_trajectory_array` live below the data and forecast layers (DESIGN.md "Layers")."""

from foreco.trajectory import Trajectory, _frozen_array, as_trajectory_array

__all__ = ["Trajectory", "as_trajectory_array"]

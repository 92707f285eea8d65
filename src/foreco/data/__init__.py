"""Data: the Trajectory type, synthetic operators, loaders, resampling and quality checks."""

from foreco.data.trajectory import Trajectory, as_trajectory_array
from foreco.data.synthetic import (
    NIRYO_ONE_LIMITS,
    OPERATOR_PROFILES,
    PROFILES,
    OperatorProfile,
    synthetic_operator,
)
from foreco.data.resample import resample
from foreco.data.loaders import (
    load_array,
    load_csv,
    load_niryo_log,
    load_parquet,
    load_trajectory,
    save_trajectory,
)
from foreco.data.quality import QualityReport, check_quality
from foreco.data.rosbag import load_rosbag

__all__ = [
    "Trajectory", "as_trajectory_array",
    "NIRYO_ONE_LIMITS", "OPERATOR_PROFILES", "PROFILES", "OperatorProfile", "synthetic_operator",
    "resample",
    "load_array", "load_csv", "load_niryo_log", "load_parquet", "load_rosbag", "load_trajectory",
    "save_trajectory",
    "QualityReport", "check_quality",
]

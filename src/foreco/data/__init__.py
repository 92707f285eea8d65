"""Data: the Trajectory type, synthetic operators, loaders, recordings, resampling and quality."""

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
)
from foreco.data.saving import save_recording, save_trajectory
from foreco.data.lerobot import load_lerobot
from foreco.data.recording import (
    PAUSE_RULES,
    as_segments,
    check_same_period,
    describe_recording,
    load_recording,
    recording_summary,
    split_segments,
    usable_segments,
)
from foreco.data.quality import (
    MotionEnvelope,
    QualityReport,
    check_quality,
    clamp_warnings,
    motion_envelope,
)
from foreco.data.rosbag import load_rosbag

__all__ = [
    "Trajectory", "as_trajectory_array",
    "NIRYO_ONE_LIMITS", "OPERATOR_PROFILES", "PROFILES", "OperatorProfile", "synthetic_operator",
    "resample",
    "load_array", "load_csv", "load_lerobot", "load_niryo_log", "load_parquet", "load_rosbag",
    "load_trajectory", "save_recording", "save_trajectory",
    "PAUSE_RULES", "as_segments", "check_same_period", "describe_recording", "load_recording",
    "recording_summary", "split_segments", "usable_segments",
    "MotionEnvelope", "QualityReport", "check_quality", "clamp_warnings", "motion_envelope",
]

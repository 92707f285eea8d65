"""Small multi-segment recordings written as the files users have (CSV with a time column)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from foreco.data import Trajectory

from ..conftest import smooth_stream


def segments(lengths: Sequence[int], period_s: float, seed: int = 0, d: int = 6
             ) -> list[Trajectory]:
    """Segments of a smooth stream at ``period_s``, each a different stretch of motion."""
    stream = smooth_stream(int(sum(lengths)) + 10 * len(lengths), d=d, seed=seed) * 0.5
    out, at = [], 0
    for k, n in enumerate(lengths):
        out.append(Trajectory(stream[at:at + n], period_s,
                              metadata={"segment": k, "n_segments": len(lengths)}))
        at += n + 10
    return out


def write_csv(path: Path, lengths: Sequence[int], period_s: float, gap_s: float = 5.0,
              seed: int = 0) -> Path:
    """A CSV recording (``time`` + ``joint_1..6``) whose segments are ``gap_s`` apart."""
    rows, t = [], 0.0
    for seg in segments(lengths, period_s, seed):
        for q in seg.q:
            rows.append([t, *q])
            t += period_s
        t += gap_s
    header = "time," + ",".join(f"joint_{j + 1}" for j in range(6))
    np.savetxt(path, np.array(rows), delimiter=",", header=header, comments="", fmt="%.9f")
    return path

"""What an interference sweep runs on: the test and training recordings of a spec, at one
period (see :mod:`foreco.experiments.sweep` for the rules).

* No ``test_trajectory`` and no ``train_trajectory``: the built-in synthetic operators at
  ``period_s`` (20 ms by default), exactly as before recordings existed.
* A test recording: every segment of it, at its own period (``period_s`` resamples it).
* A training recording: its first ``alpha`` share, by segment (a single segment is split
  inside); the same file as the test one is split by segment, train first.
* The synthetic operators at a recording's period other than 20 ms: built at 20 ms (as many
  commands as they would have at the recording's period) and resampled to it.
* ``n_commands`` keeps the first ``n_commands`` test commands, in segment order.

Every choice is in :attr:`SweepData.notes`, which the sweep prints and writes to
``data.json``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from foreco.errors import ConfigError, DataError

__all__ = ["SYNTHETIC_PERIOD_S", "SweepData", "describe_data", "load_sweep_data"]

#: period of the built-in synthetic operators (the paper's Omega)
SYNTHETIC_PERIOD_S = 0.02


@dataclass(frozen=True)
class SweepData:
    """The recordings a spec runs on, at the sweep's one period.

    Attributes
    ----------
    train, test : list of Trajectory
        Training and test segments (every segment used; see ``notes``).
    period_s : float
        Omega of the sweep (the test data's, or the resampled one).
    notes : tuple of str
        Where the data came from, and anything resampled, cut or split.
    """

    train: list
    test: list
    period_s: float
    notes: tuple[str, ...] = ()

    def describe(self) -> dict[str, Any]:
        """Plain data for ``data.json`` and the report."""
        return describe_data(self.test, self.train, self.period_s, self.notes)


def describe_data(test: Sequence[Any], train: Sequence[Any] | None, period_s: float,
                  notes: Sequence[str] = ()) -> dict[str, Any]:
    """What a sweep ran on: period, segments and commands of the test (and training) data."""
    from foreco.data.recording import describe_recording

    def one(segments):
        return {"description": describe_recording(segments),
                "n_segments": len(segments), "n_commands": int(sum(len(s) for s in segments)),
                "segment_lengths": [len(s) for s in segments],
                "segment_ids": [s.metadata.get("segment", k) for k, s in enumerate(segments)],
                "source": str(segments[0].metadata.get("source", "")),
                "joint_names": list(segments[0].joint_names)}

    out = {"period_s": float(period_s), "test": one(list(test)), "notes": list(notes)}
    if train:
        out["train"] = one(list(train))
    return out


def load_sweep_data(spec: Any) -> SweepData:
    """The recordings of ``spec`` (a :class:`~foreco.experiments.sweep.SweepSpec`); see the
    module docstring."""
    import dataclasses

    from foreco.data.recording import (check_same_period, describe_recording, load_recording,
                                       split_segments)
    from foreco.experiments.datasets import (DatasetConfig, operator_at_period,
                                             operator_datasets)

    n_data = 187_109 if spec.n_commands is None else max(spec.n_commands, 1000)
    synthetic = DatasetConfig(n_commands=n_data, seed=spec.data_seed, cache_dir=spec.cache_dir,
                              period_s=SYNTHETIC_PERIOD_S if spec.period_s is None
                              else float(spec.period_s))
    if spec.test_trajectory is None and spec.train_trajectory is None:
        experienced, inexperienced = operator_datasets(synthetic, show_progress=False)
        train = experienced.split(spec.alpha)[0] if spec.alpha < 1.0 else experienced
        return SweepData([train], _cut([inexperienced], spec.n_commands, [])[0],
                         synthetic.period_s)
    notes: list[str] = []

    def recording(path: str, role: str) -> list:
        segments = load_recording(path, period_s=spec.period_s, pauses=spec.pauses)
        try:
            check_same_period(segments, f"sweep.{role}")
        except DataError as exc:
            raise ConfigError(f"sweep.{role} {path!r}: {exc}") from None
        how = "" if spec.period_s is None else \
            f", resampled to {float(spec.period_s) * 1e3:.4g} ms"
        notes.append(f"{role} {path}: {describe_recording(segments)}{how}")
        return segments

    test = recording(spec.test_trajectory, "test_trajectory") if spec.test_trajectory else None
    same = bool(spec.test_trajectory and spec.train_trajectory
                and Path(spec.test_trajectory).resolve() == Path(spec.train_trajectory).resolve())
    train = None
    if spec.train_trajectory and not same:
        train = recording(spec.train_trajectory, "train_trajectory")

    def at_period(profile: str, period: float):
        # built at 20 ms, as many commands as n_commands at ``period`` once resampled
        n_build = max(n_data, int(np.ceil(n_data * period / synthetic.period_s)))
        config = dataclasses.replace(synthetic, n_commands=n_build)
        return operator_at_period(profile, config, period)

    if test is None:
        period = train[0].period_s
        inexperienced, note = at_period("inexperienced", period)
        test = [inexperienced]
        notes.append(f"test: the synthetic inexperienced operator ({len(inexperienced):,} "
                     f"commands){'; ' + note if note else ''}")
    period = float(test[0].period_s)
    if train is not None and not np.isclose(train[0].period_s, period, rtol=1e-9, atol=0.0):
        raise ConfigError(
            f"sweep: train_trajectory {spec.train_trajectory!r} is at "
            f"{train[0].period_s * 1e3:.4g} ms but the test data is at {period * 1e3:.4g} ms; "
            f"set sweep.period_s to resample both to one period")
    if same:
        if spec.alpha >= 1.0:
            raise ConfigError("sweep: train_trajectory and test_trajectory are the same file, "
                              "so sweep.alpha must be < 1 (train on its first alpha share, "
                              "test on the rest)")
        train, test = split_segments(test, spec.alpha)
        notes.append(f"train_trajectory = test_trajectory: trained on the first {len(train)} "
                     f"segment(s) ({sum(len(s) for s in train):,} commands, alpha = "
                     f"{spec.alpha:g}), tested on the other {len(test)} "
                     f"({sum(len(s) for s in test):,} commands)")
    elif train is None:
        experienced, note = at_period("experienced", period)
        train = [experienced.split(spec.alpha)[0] if spec.alpha < 1.0 else experienced]
        notes.append(f"train: the first {spec.alpha:g} of the synthetic experienced operator "
                     f"({len(train[0]):,} commands){'; ' + note if note else ''}")
    elif spec.alpha < 1.0:
        train = split_segments(train, spec.alpha)[0]  # one segment: split inside it
        notes.append(f"train: the first {sum(len(s) for s in train):,} commands of "
                     f"train_trajectory, in {len(train)} segment(s) (alpha = {spec.alpha:g})")
    test = _cut(test, spec.n_commands, notes)[0]
    return SweepData(list(train), test, period, tuple(notes))


def _cut(segments: list, n_commands: int | None, notes: list[str]) -> tuple[list, str]:
    """The first ``n_commands`` commands of ``segments`` in order; a note in ``notes`` if cut."""
    total = sum(len(s) for s in segments)
    if n_commands is None or n_commands >= total:
        return list(segments), ""
    kept, left = [], n_commands
    for seg in segments:
        if left <= 0:
            break
        kept.append(seg if len(seg) <= left else seg[:left])
        left -= len(kept[-1])
    cut = len(kept[-1]) < len(segments[len(kept) - 1])
    note = (f"n_commands = {n_commands}: the sweep uses the first {n_commands:,} of the "
            f"{total:,} test commands: {len(kept)} of {len(segments)} segment(s)"
            f"{', the last of them cut' if cut else ''}")
    notes.append(note)
    return kept, note

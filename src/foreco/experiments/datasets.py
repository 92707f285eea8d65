"""The built-in datasets of the experiments, generated once and cached on disk."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from foreco.config import config_hash
from foreco.data.trajectory import Trajectory
from foreco.errors import ConfigError
from foreco.progress import progress_bar


@dataclass(frozen=True)
class DatasetConfig:
    """Which synthetic operators to build."""

    n_commands: int = 187_109
    period_s: float = 0.02
    seed: int = 0
    #: where built operators are cached; None: the user's cache folder, resolved when used
    #: (:func:`default_cache_dir`); a path given explicitly is used as given (a relative one
    #: relative to the working directory)
    cache_dir: str | None = None

    def __post_init__(self) -> None:
        if self.cache_dir is not None and not isinstance(self.cache_dir, str):
            raise ConfigError(f"data.cache_dir must be a path (str) or None, got "
                              f"{self.cache_dir!r}")
        if not isinstance(self.n_commands, int) or self.n_commands < 1000:
            raise ConfigError(f"data.n_commands must be an int >= 1000, got {self.n_commands!r}")
        if not self.period_s > 0:
            raise ConfigError(f"data.period_s must be > 0, got {self.period_s!r}")


_PROFILES = ("experienced", "inexperienced")


def default_cache_dir() -> Path:
    """The user's cache folder for foreco: ``$XDG_CACHE_HOME/foreco`` when ``XDG_CACHE_HOME``
    is set to an absolute path (the XDG base-directory rule ignores a relative one), else
    ``~/.cache/foreco``. Read from the environment at each call, not at import."""
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    base = Path(xdg) if xdg and os.path.isabs(xdg) else Path.home() / ".cache"
    return base / "foreco"


def resolve_cache_dir(cache_dir: str | os.PathLike | None) -> Path:
    """``cache_dir`` as a path: None is :func:`default_cache_dir`; an explicit path is kept
    (``~`` expanded; a relative path stays relative to the working directory)."""
    return default_cache_dir() if cache_dir is None else Path(cache_dir).expanduser()


def profile_seed(profile: str, seed: int) -> int:
    """Seed of one operator: the two operators get independent streams from one config seed."""
    child = np.random.SeedSequence(seed).spawn(len(_PROFILES))[_PROFILES.index(profile)]
    return int(child.generate_state(1)[0])


def operator_dataset(profile: str, config: DatasetConfig) -> Trajectory:
    """One synthetic operator, loaded from the cache when it was built before."""
    from foreco._version import __version__
    from foreco.data import load_trajectory, save_trajectory, synthetic_operator
    from foreco.data.synthetic import GENERATOR_VERSION

    key = config_hash((profile, config.n_commands, config.period_s, config.seed, __version__,
                       GENERATOR_VERSION))
    path = resolve_cache_dir(config.cache_dir) / f"{profile}-{config.seed}-{key}.npz"
    if path.is_file():
        return load_trajectory(path)
    traj = synthetic_operator(profile=profile, n_commands=config.n_commands,
                              period_s=config.period_s, seed=profile_seed(profile, config.seed))
    path.parent.mkdir(parents=True, exist_ok=True)
    save_trajectory(traj, path)
    return traj


def operator_datasets(config: DatasetConfig, show_progress: bool = True) -> tuple[Trajectory, Trajectory]:
    """The experienced (training) and inexperienced (test) operators."""
    built = [operator_dataset(p, config) for p in progress_bar(_PROFILES, "data", show_progress)]
    return built[0], built[1]


def operator_at_period(profile: str, config: DatasetConfig, period_s: float
                       ) -> tuple[Trajectory, str]:
    """A synthetic operator at ``period_s``, and a note saying how it got there.

    The operator is built at ``config.period_s`` (cached) and, when ``period_s`` differs,
    resampled to it (:func:`foreco.data.resample`: joints interpolated linearly). That is the
    one rule: the generator's own tracking constants are tuned for 20 ms and it refuses periods
    above its tracking time, so a 150 ms recording is met by the 20 ms operator resampled, not
    by a different generator. The note is empty when nothing was resampled.
    """
    import math

    from foreco.data.resample import resample

    traj = operator_dataset(profile, config)
    if math.isclose(float(period_s), config.period_s, rel_tol=1e-9, abs_tol=0.0):
        return traj, ""
    out = resample(traj, float(period_s))
    return out, (f"the synthetic {profile} operator was built at {config.period_s * 1e3:.4g} ms "
                 f"and resampled to {float(period_s) * 1e3:.4g} ms ({len(out):,} commands)")

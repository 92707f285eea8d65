"""Loss processes: each returns a per-command delay array in seconds (``inf`` = lost).

Delivered commands get ``delay_s`` (default 0: an ideal link apart from the losses), so any
deadline >= ``delay_s`` makes them on time.
"""

from __future__ import annotations

import numpy as np

from foreco.errors import ConfigError


def _check_count(value: object, name: str, minimum: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ConfigError(f"'{name}' must be an int >= {minimum}, got {value!r}")
    return int(value)


def _check_probability(value: object, name: str) -> float:
    p = float(value)  # type: ignore[arg-type]
    if not 0.0 <= p <= 1.0:
        raise ConfigError(f"'{name}' must be a probability in [0, 1], got {value!r}")
    return p


def _check_rng(rng: object) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise ConfigError(f"'rng' must be a numpy.random.Generator, got {type(rng).__name__}")
    return rng


def _delays_from_mask(lost: np.ndarray, delay_s: float) -> np.ndarray:
    delays = np.full(lost.shape, float(delay_s))
    delays[lost] = np.inf
    return delays


def independent_losses(n_commands: int, p_loss: float, rng: np.random.Generator,
                       delay_s: float = 0.0) -> np.ndarray:
    """Each command is lost independently with probability ``p_loss``.

    Returns
    -------
    ndarray of shape (n_commands,)
    """
    n = _check_count(n_commands, "n_commands")
    p = _check_probability(p_loss, "p_loss")
    return _delays_from_mask(_check_rng(rng).random(n) < p, delay_s)


def burst_losses(n_commands: int, burst_len: int, n_bursts: int, rng: np.random.Generator,
                 delay_s: float = 0.0, margin: int = 0, min_gap: int = 1) -> np.ndarray:
    """``n_bursts`` bursts of exactly ``burst_len`` consecutive losses at random positions.

    Every burst is followed by at least ``min_gap`` delivered commands (>= 1, so bursts never
    touch and each run of losses has exactly ``burst_len`` commands). ``margin`` keeps the first
    ``margin`` commands delivered (e.g. so a forecaster has its R commands of history).
    Positions are uniform over all placements that satisfy these constraints.

    Returns
    -------
    ndarray of shape (n_commands,)
    """
    n = _check_count(n_commands, "n_commands")
    k = _check_count(burst_len, "burst_len", 1)
    b = _check_count(n_bursts, "n_bursts")
    m = _check_count(margin, "margin")
    g = _check_count(min_gap, "min_gap", 1)
    rng = _check_rng(rng)
    # each burst occupies k slots plus g delivered separators after it
    free = n - m - b * (k + g)
    if free < 0:
        raise ConfigError(
            f"{b} bursts of {k} losses (plus {g} separator(s) each and margin {m}) need "
            f"{m + b * (k + g)} commands, got n_commands={n}"
        )
    # stars and bars: choose where the b blocks sit among the free slots
    offsets = np.sort(rng.choice(free + b, size=b, replace=False)) if b else np.array([], int)
    starts = m + offsets + np.arange(b) * (k + g - 1)
    lost = np.zeros(n, dtype=bool)
    for start in starts:
        lost[start:start + k] = True
    return _delays_from_mask(lost, delay_s)


def gilbert_elliott(n_commands: int, p_good_to_bad: float, p_bad_to_good: float,
                    rng: np.random.Generator, loss_good: float = 0.0, loss_bad: float = 1.0,
                    delay_s: float = 0.0) -> np.ndarray:
    """Two-state Markov (Gilbert-Elliott) losses: bursty losses with mean burst
    ``1 / p_bad_to_good`` when ``loss_bad = 1``.

    The chain starts in its stationary distribution.

    Returns
    -------
    ndarray of shape (n_commands,)
    """
    n = _check_count(n_commands, "n_commands")
    p_gb = _check_probability(p_good_to_bad, "p_good_to_bad")
    p_bg = _check_probability(p_bad_to_good, "p_bad_to_good")
    lg = _check_probability(loss_good, "loss_good")
    lb = _check_probability(loss_bad, "loss_bad")
    if p_gb + p_bg == 0:
        raise ConfigError("'p_good_to_bad' and 'p_bad_to_good' cannot both be 0")
    rng = _check_rng(rng)
    bad = np.empty(n, dtype=bool)
    flips = rng.random(n)
    state = rng.random() < p_gb / (p_gb + p_bg)
    for i in range(n):  # a two-state chain: sequential by nature, cheap at these sizes
        bad[i] = state
        state = flips[i] >= p_bg if state else flips[i] < p_gb
    lost = rng.random(n) < np.where(bad, lb, lg)
    return _delays_from_mask(lost, delay_s)

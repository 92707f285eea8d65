"""ns-3 as a backend of the 802.11 channel: the system of docs/channel_model.md simulated by
ns-3 3.44 (the PyPI wheel ``ns3``, cppyy bindings; ``pip install 'foreco[ns3]'``).

The scenario (C++, ``_ns3_scenario.cpp`` next to this file, compiled at run time by cppyy and
called once per replication): ``n_stations`` 802.11g stations (ERP-OFDM 54 Mb/s data, ACK at
24 Mb/s, short slot 9 us, SIFS 10 us, DCF with AIFSN 2 = DIFS, CW 15..1023, frame retry
limit 7, no RTS/CTS, no aggregation, non-QoS ad-hoc MAC: no beacons, no association) send
one 134-byte MPDU every ``period_s`` (independent uniform phases) to one receiver (the AP),
over a SpectrumWifiPhy on a MultiModelSpectrumChannel. Every station hears every other at
-50 dBm, the AP at -64 dBm. The interferer is a non-802.11 signal put on the same channel:
20 MHz over channel 1, received at -63 dBm by the AP (below the -62 dBm CCA energy-detect
threshold, 1 dB above the data: the AP decodes nothing it overlaps) and at -100 dBm by the
stations (it never freezes their backoff, nor touches the ACKs). Its activity: windows of
``t_if_s`` from t = 0, each active with probability ``p_if``, consecutive ones merged into
one transmission.

``mode="forced"``: every frame that becomes head of line gets a fresh stage-0 counter (the
model's assumption): a frame that finds the MAC queue empty calls the Txop's public
``StartBackoffNow(U{0..CWmin}, 0)`` right before it is enqueued (a frame behind another gets
the backoff ns-3 draws after every transmission). ``mode="stock"``: ns-3's DCF as it is
(immediate access on a medium idle for DIFS, EIFS after a reception error, post-backoff).
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
import time
from dataclasses import dataclass, field
from numbers import Integral, Real
from pathlib import Path
from typing import Any

import numpy as np

from foreco.errors import ConfigError, ForecoError

#: outcome codes of :attr:`Ns3Result.outcome`
DELIVERED, RETRY_LIMIT, QUEUE_FULL = 0, 1, 2
OUTCOMES = ("delivered", "retry_limit", "queue_full")
MODES = ("forced", "stock")
INSTALL_HINT = "pip install 'foreco[ns3]'"
#: path losses of the scenario [dB]: station-station, station-AP, interferer-AP,
#: interferer-station (16 dBm Wi-Fi transmit power, 0 dBm interferer)
LOSSES_DB = (66.0, 80.0, 63.0, 100.0)
#: non-QoS MAC header (24) + FCS (4) + LLC/SNAP (8) around the payload ns-3 is given
_MPDU_OVERHEAD = 36
_TIME_BATCHES = 10

_COMPILED = False


def ns3_available() -> tuple[bool, str]:
    """Whether the ns-3 backend can run here (without importing ns-3, which takes ~35 s);
    the reason when it cannot."""
    for module in ("ns", "cppyy"):
        try:
            found = importlib.util.find_spec(module) is not None
        except (ImportError, ValueError):
            found = False
        if not found:
            return False, (f"the ns-3 Python bindings (module {module!r}) are not installed: "
                           f"{INSTALL_HINT}")
    return True, ""


def ns3_version() -> str:
    """Version of the installed ``ns3`` distribution ('' if unknown)."""
    from importlib import metadata

    try:
        return metadata.version("ns3")
    except metadata.PackageNotFoundError:
        return ""


def _load() -> Any:
    """Import ns-3 and compile the scenario once per process; ``cppyy.gbl.foreco_ns3``."""
    global _COMPILED
    ok, why = ns3_available()
    if not ok:
        raise ForecoError(why)
    try:
        from ns import ns  # noqa: F401  (loads the ns-3 libraries and headers)
        import cppyy
    except Exception as exc:  # a broken install: say what to do
        raise ForecoError(f"ns-3 could not be imported ({exc}); {INSTALL_HINT}") from exc
    if not _COMPILED:
        source = (Path(__file__).with_name("_ns3_scenario.cpp")).read_text()
        cppyy.cppdef(source)
        _COMPILED = True
    return cppyy.gbl.foreco_ns3


@dataclass(frozen=True)
class Ns3Result:
    """One ns-3 run (or several replications) and its statistics.

    Per-frame arrays cover the frames sent at or after ``warmup_s`` in every replication:
    ``station``, ``send_s`` (app send time, in its replication), ``delay_s`` (ACK time - send
    + ``transport_delay_s``; ``inf`` = lost: retry limit or queue full), ``attempts``
    (transmissions), ``outcome`` (:data:`OUTCOMES` codes), ``replication``.
    ``a``: delivered after exactly j retransmissions (j = 0 .. retry_limit - 1), dropped at the
    retry limit last, over the frames admitted to the MAC queue. ``loss``: lost fraction of all
    frames (queue full included). ``p_fail``: failed fraction of attempts; ``p_collision`` /
    ``p_interference``: fraction of attempts whose data overlapped another station's data /
    an active interferer window (both can hold); ``p_unexplained``: failed attempts with
    neither. ``se``: standard errors by batch means, over replications when there are at
    least 2, else over 10 equal time batches of one run (``se_method`` says which; time
    batches miss the variance over station phase draws).
    """

    profile: str
    n_stations: int
    p_if: float
    t_if_s: float
    duration_s: float
    period_s: float
    queue_size: int
    transport_delay_s: float
    mode: str
    seed: int
    warmup_s: float
    deadline_s: float
    replications: int
    station: np.ndarray
    send_s: np.ndarray
    delay_s: np.ndarray
    attempts: np.ndarray
    outcome: np.ndarray
    replication: np.ndarray
    n_attempts: int
    p_fail: float
    p_collision: float
    p_interference: float
    p_unexplained: float
    a: tuple[float, ...]
    loss: float
    queue_full: float
    mean_delay_s: float
    p99_delay_s: float
    p_late: float
    se: dict[str, Any]
    se_method: str
    ns3_version: str
    ns3: dict[str, Any] = field(default_factory=dict)   # what ns-3 used (sizes, times, powers)
    wall_s: float = 0.0

    @property
    def n_frames(self) -> int:
        return int(self.outcome.size)

    def scenario(self) -> dict[str, Any]:
        """The arguments of :func:`run_ns3` that produced this result."""
        keys = ("profile", "n_stations", "p_if", "t_if_s", "duration_s", "period_s",
                "queue_size", "transport_delay_s", "mode", "seed", "warmup_s", "deadline_s",
                "replications")
        return {k: getattr(self, k) for k in keys}

    def summary(self) -> dict[str, Any]:
        """Scalars only (JSON-ready)."""
        return {**self.scenario(), "frames": self.n_frames, "attempts": self.n_attempts,
                "p_fail": self.p_fail, "p_collision": self.p_collision,
                "p_interference": self.p_interference, "p_unexplained": self.p_unexplained,
                "a": list(self.a), "loss": self.loss, "queue_full": self.queue_full,
                "mean_delay_s": self.mean_delay_s, "p99_delay_s": self.p99_delay_s,
                "p_late": self.p_late, "se": self.se, "se_method": self.se_method,
                "ns3_version": self.ns3_version, "ns3": self.ns3, "wall_s": self.wall_s}

    def to_text(self) -> str:
        """ns-3's per-attempt figures and a_j as text."""
        se = self.se
        a = " ".join(f"{x:.4f}" for x in self.a)
        return "\n".join([
            f"ns-3 {self.ns3_version} ({self.mode} backoff), {self.profile}, "
            f"{self.n_stations} stations, p_if {self.p_if:g}, t_if {self.t_if_s * 1e3:g} ms, "
            f"{self.replications} x {self.duration_s:g} s (warm-up {self.warmup_s:g} s), "
            f"seed {self.seed}: {self.n_frames} frames, {self.n_attempts} attempts",
            f"  per-attempt failure   {self.p_fail:.4f} ± {se['p_fail']:.4f} "
            f"(collision {self.p_collision:.4f}, interference {self.p_interference:.4f}, "
            f"neither {self.p_unexplained:.4f})",
            f"  a_j (loss last)       {a}",
            f"  MAC loss a_R          {self.a[-1]:.4f} ± {se['a'][-1]:.4f}; queue full "
            f"{self.queue_full:.4f}",
            f"  standard errors: batch means over {self.se_method}",
        ])


def _check_int(value: object, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, Integral) or value < minimum:
        raise ConfigError(f"'{name}' must be an int >= {minimum}, got {value!r}")
    return int(value)


def _check_real(value: object, name: str, low: float, high: float = math.inf,
                low_open: bool = False, high_open: bool = False) -> float:
    ok = not isinstance(value, bool) and isinstance(value, Real) and math.isfinite(float(value))
    if ok:
        v = float(value)
        ok = (v > low if low_open else v >= low) and (v < high if high_open else v <= high)
    if not ok:
        if math.isinf(high):
            where = f"{'>' if low_open else '>='} {low:g}"
        else:
            where = f"in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
        raise ConfigError(f"'{name}' must be a finite number {where}, got {value!r}")
    return float(value)


def check_ns3_args(profile: object = "802.11g", n_stations: object = 25, p_if: object = 0.3,
                   t_if_s: object = 0.01, duration_s: object = 10.0, period_s: object = 0.02,
                   queue_size: object = 10, transport_delay_s: object = 0.0,
                   mode: object = "forced", seed: object = 0, warmup_s: object = 0.5,
                   deadline_s: object = None, replications: object = 1) -> dict[str, Any]:
    """Validate the arguments of :func:`run_ns3` (no ns-3 needed); ConfigError names the
    field and the value."""
    from foreco.channel.profiles import get_profile

    prof = get_profile(profile) if isinstance(profile, str) else None
    if prof is None or prof.name != "802.11g":
        raise ConfigError(f"'profile' must be '802.11g' (the ns-3 scenario is ERP-OFDM), got "
                          f"{profile!r}")
    args = {
        "profile": prof.name,
        "n_stations": _check_int(n_stations, "n_stations", 1),
        "p_if": _check_real(p_if, "p_if", 0.0, 1.0),
        "t_if_s": _check_real(t_if_s, "t_if_s", 0.0, low_open=True),
        "duration_s": _check_real(duration_s, "duration_s", 0.0, low_open=True),
        "period_s": _check_real(period_s, "period_s", 0.0, low_open=True),
        "queue_size": _check_int(queue_size, "queue_size", 1),
        "transport_delay_s": _check_real(transport_delay_s, "transport_delay_s", 0.0),
        "seed": _check_int(seed, "seed", 0),
        "warmup_s": _check_real(warmup_s, "warmup_s", 0.0),
        "replications": _check_int(replications, "replications", 1),
    }
    if mode not in MODES:
        raise ConfigError(f"'mode' must be one of {list(MODES)}, got {mode!r}")
    args["mode"] = mode
    if args["n_stations"] > 500:
        raise ConfigError(f"'n_stations' must be <= 500, got {n_stations!r}")
    if args["warmup_s"] >= args["duration_s"]:
        raise ConfigError(f"'warmup_s' ({warmup_s!r}) must be shorter than 'duration_s' "
                          f"({duration_s!r})")
    if args["period_s"] > args["duration_s"] - args["warmup_s"]:
        raise ConfigError(f"'period_s' ({period_s!r}) must fit in the measured time "
                          f"duration_s - warmup_s = {args['duration_s'] - args['warmup_s']:g} s")
    windows = (args["duration_s"] + _drain_s(args["queue_size"])) / args["t_if_s"]
    if args["p_if"] > 0 and windows > 5e6:
        raise ConfigError(f"'t_if_s' = {t_if_s!r} cuts the run into {windows:.3g} interferer "
                          "windows (at most 5e6)")
    args["deadline_s"] = (args["period_s"] if deadline_s is None
                          else _check_real(deadline_s, "deadline_s", 0.0))
    return args


def _drain_s(queue_size: int) -> float:
    """Time simulated after the last send so that every queued frame finishes."""
    return 0.1 + 0.05 * queue_size


def _bursts(active: np.ndarray, t_if_s: float) -> tuple[list[float], list[float]]:
    """Merged runs of active windows as (start, duration) lists."""
    if not active.any():
        return [], []
    edges = np.diff(np.concatenate([[0], active.astype(np.int8), [0]]))
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1)
    return (starts * t_if_s).tolist(), ((ends - starts) * t_if_s).tolist()


def run_ns3(profile: str = "802.11g", n_stations: int = 25, p_if: float = 0.3,
            t_if_s: float = 0.01, duration_s: float = 10.0, period_s: float = 0.02,
            queue_size: int = 10, transport_delay_s: float = 0.0, mode: str = "forced",
            seed: int = 0, warmup_s: float = 0.5, deadline_s: float | None = None,
            replications: int = 1) -> Ns3Result:
    """Simulate the scenario of the module docstring in ns-3.

    Each of the ``replications`` runs lasts ``duration_s`` (frames sent in the first
    ``warmup_s`` are discarded), with its own station phases and interferer windows (numpy,
    from ``SeedSequence([seed, replication])``) and ns-3 run number (``RngSeedManager``
    seed from ``seed``, run = replication + 1): the same arguments give the same numbers.
    ``deadline_s`` (default one period) is the one of ``p_late = P(delay > deadline)``, lost
    frames counted late.

    Raises
    ------
    ConfigError
        A bad argument (named, with its value).
    ForecoError
        ns-3 is not installed (``pip install 'foreco[ns3]'``).
    """
    args = check_ns3_args(profile, n_stations, p_if, t_if_s, duration_s, period_s, queue_size,
                          transport_delay_s, mode, seed, warmup_s, deadline_s, replications)
    from foreco.channel.profiles import get_profile

    prof = get_profile(args["profile"])
    mpdu = prof.payload_bytes + prof.mac_header_bytes
    packet_bytes = mpdu - _MPDU_OVERHEAD
    if packet_bytes < 1:
        raise ConfigError(f"profile {prof.name!r}: payload_bytes + mac_header_bytes = {mpdu} "
                          f"must exceed {_MPDU_OVERHEAD} bytes of 802.11 framing")
    lib = _load()
    import cppyy

    vec = cppyy.gbl.std.vector["double"]
    n, dur, per, tif = args["n_stations"], args["duration_s"], args["period_s"], args["t_if_s"]
    end = dur + _drain_s(args["queue_size"])
    started = time.perf_counter()
    parts: list[dict[str, np.ndarray]] = []
    info: dict[str, Any] = {}
    for rep in range(args["replications"]):
        rng = np.random.default_rng(np.random.SeedSequence([args["seed"], rep]))
        phases = rng.uniform(0.0, per, n)
        n_windows = int(math.ceil(end / tif))
        active = (rng.random(n_windows) < args["p_if"]) if args["p_if"] > 0 else \
            np.zeros(n_windows, bool)
        starts, lengths = _bursts(active, tif)
        out = lib.Out()
        lib.Run(n, dur, end, per, args["queue_size"], args["mode"] == "forced", args["seed"],
                rep + 1, packet_bytes, vec(phases.tolist()), vec(starts), vec(lengths),
                *LOSSES_DB, out)
        info = {"mpdu_bytes": int(out.mpdu_bytes), "ppdu_s": float(out.ppdu_s),
                "data_s": float(out.ppdu_s) - prof_signal_extension_s(),
                "slot_s": float(out.slot_s), "sifs_s": float(out.sifs_s),
                "cw_min": int(out.cw_min), "cw_max": int(out.cw_max), "aifsn": int(out.aifsn),
                "retry_limit": int(out.retry_limit), "unexpected_drops": int(out.other_drops),
                "rx_dbm": {"interferer_at_ap": float(out.rx_if_at_ap_dbm),
                           "interferer_at_station": float(out.rx_if_at_sta_dbm),
                           "data_at_ap": float(out.rx_data_at_ap_dbm)},
                "losses_db": dict(zip(("sta_sta", "sta_ap", "if_ap", "if_sta"), LOSSES_DB)),
                "packet_bytes": packet_bytes}
        if info["mpdu_bytes"] != mpdu:
            raise ForecoError(f"ns-3 sent {info['mpdu_bytes']}-byte MPDUs, not {mpdu}")
        parts.append(_collect(out, active, tif, info["data_s"], rep))
    wall = time.perf_counter() - started
    return _result(args, parts, info, wall)


def prof_signal_extension_s() -> float:
    """The 2.4 GHz OFDM signal extension ns-3 appends to every ERP PPDU (6 us): not data."""
    return 6e-6


def _collect(out: Any, active: np.ndarray, t_if_s: float, data_s: float,
             rep: int) -> dict[str, np.ndarray]:
    """The C++ records as arrays, with each attempt's outcome and overlaps."""
    def arr(v: Any, dtype: Any) -> np.ndarray:
        return np.fromiter(v, dtype=dtype, count=v.size())

    f_station = arr(out.f_station, np.int64)
    f_send = arr(out.f_send, float)
    f_done = arr(out.f_done, float)
    f_att = arr(out.f_attempts, np.int64)
    f_out = arr(out.f_outcome, np.int64)
    t_station = arr(out.t_station, np.int64)
    t_frame = arr(out.t_frame, np.int64)
    t_start = arr(out.t_start, float)
    # attempt k of a frame failed unless it is the last one of a delivered frame
    order = np.lexsort((t_start, t_frame))
    t_frame, t_start, t_station = t_frame[order], t_start[order], t_station[order]
    first = np.searchsorted(t_frame, t_frame, side="left")
    index = np.arange(t_frame.size) - first
    ok = (f_out[t_frame] == DELIVERED) & (index == f_att[t_frame] - 1)
    # overlaps of the data portion [start, start + data_s)
    if active.any():
        w0 = np.minimum((t_start / t_if_s).astype(np.int64), active.size - 1)
        w1 = np.minimum(((t_start + data_s) / t_if_s - 1e-9).astype(np.int64), active.size - 1)
        cum = np.concatenate([[0], np.cumsum(active)])
        hit = (cum[w1 + 1] - cum[w0]) > 0
    else:
        hit = np.zeros(t_start.size, bool)
    by_time = np.argsort(t_start, kind="stable")
    s = t_start[by_time]
    close = np.diff(s) < data_s
    coll_sorted = np.zeros(s.size, bool)
    coll_sorted[:-1] |= close
    coll_sorted[1:] |= close
    coll = np.empty_like(coll_sorted)
    coll[by_time] = coll_sorted
    return {"f_station": f_station, "f_send": f_send, "f_done": f_done, "f_att": f_att,
            "f_out": f_out, "t_send": f_send[t_frame], "t_ok": ok, "t_hit": hit,
            "t_coll": coll, "rep": rep}


def _stats(outcome: np.ndarray, attempts: np.ndarray, delay: np.ndarray, t_ok: np.ndarray,
           t_hit: np.ndarray, t_coll: np.ndarray, retry_limit: int,
           deadline_s: float) -> dict[str, Any]:
    admitted = outcome != QUEUE_FULL
    n_adm = max(int(admitted.sum()), 1)
    a = [float(np.sum((outcome == DELIVERED) & (attempts == j + 1))) / n_adm
         for j in range(retry_limit)]
    a.append(float(np.sum(outcome == RETRY_LIMIT)) / n_adm)
    done = delay[np.isfinite(delay)]
    n_t = max(t_ok.size, 1)
    return {
        "p_fail": float(np.sum(~t_ok)) / n_t,
        "p_collision": float(np.sum(t_coll)) / n_t,
        "p_interference": float(np.sum(t_hit)) / n_t,
        "p_unexplained": float(np.sum(~t_ok & ~t_hit & ~t_coll)) / n_t,
        "a": a,
        "loss": float(np.mean(np.isinf(delay))) if delay.size else math.nan,
        "queue_full": float(np.mean(outcome == QUEUE_FULL)) if delay.size else math.nan,
        "mean_delay_s": float(done.mean()) if done.size else math.nan,
        "p99_delay_s": float(np.percentile(done, 99)) if done.size else math.nan,
        "p_late": float(np.mean(delay > deadline_s)) if delay.size else math.nan,
    }


def _result(args: dict[str, Any], parts: list[dict[str, Any]], info: dict[str, Any],
            wall: float) -> Ns3Result:
    warm, dur, trans = args["warmup_s"], args["duration_s"], args["transport_delay_s"]
    retry_limit = info["retry_limit"]
    frames, attempts_parts = [], []
    for p in parts:
        keep = p["f_send"] >= warm
        pending = keep & (p["f_out"] == 3)
        if pending.any():
            raise ForecoError(f"ns-3: {int(pending.sum())} frames still queued "
                              f"{_drain_s(args['queue_size']):g} s after the last send")
        delay = np.where(p["f_out"] == DELIVERED, p["f_done"] - p["f_send"] + trans, math.inf)
        frames.append({"station": p["f_station"][keep], "send_s": p["f_send"][keep],
                       "delay_s": delay[keep], "attempts": p["f_att"][keep],
                       "outcome": p["f_out"][keep],
                       "replication": np.full(int(keep.sum()), p["rep"], np.int64)})
        tkeep = p["t_send"] >= warm
        attempts_parts.append({k: p[k][tkeep] for k in ("t_send", "t_ok", "t_hit", "t_coll")}
                              | {"rep": np.full(int(tkeep.sum()), p["rep"], np.int64)})
    cat = {k: np.concatenate([f[k] for f in frames]) for k in frames[0]}
    att = {k: np.concatenate([f[k] for f in attempts_parts]) for k in attempts_parts[0]}
    total = _stats(cat["outcome"], cat["attempts"], cat["delay_s"], att["t_ok"], att["t_hit"],
                   att["t_coll"], retry_limit, args["deadline_s"])
    # batch means: replications, or equal time batches of the measured interval
    if args["replications"] >= 2:
        method = f"{args['replications']} replications"
        f_batch, t_batch, n_b = cat["replication"], att["rep"], args["replications"]
    else:
        n_b = _TIME_BATCHES
        method = f"{n_b} time batches of one run"
        width = (dur - warm) / n_b
        f_batch = np.minimum(((cat["send_s"] - warm) / width).astype(np.int64), n_b - 1)
        t_batch = np.minimum(((att["t_send"] - warm) / width).astype(np.int64), n_b - 1)
    batches = [_stats(cat["outcome"][f_batch == b], cat["attempts"][f_batch == b],
                      cat["delay_s"][f_batch == b], att["t_ok"][t_batch == b],
                      att["t_hit"][t_batch == b], att["t_coll"][t_batch == b], retry_limit,
                      args["deadline_s"]) for b in range(n_b)]
    se: dict[str, Any] = {}
    for key, value in total.items():
        if key == "a":
            m = np.array([b["a"] for b in batches])
            se["a"] = (m.std(axis=0, ddof=1) / math.sqrt(n_b)).tolist()
        else:
            v = np.array([b[key] for b in batches], float)
            v = v[np.isfinite(v)]
            se[key] = float(v.std(ddof=1) / math.sqrt(v.size)) if v.size >= 2 else math.nan
    return Ns3Result(
        **args, **cat, n_attempts=int(att["t_ok"].size), p_fail=total["p_fail"],
        p_collision=total["p_collision"], p_interference=total["p_interference"],
        p_unexplained=total["p_unexplained"], a=tuple(total["a"]), loss=total["loss"],
        queue_full=total["queue_full"], mean_delay_s=total["mean_delay_s"],
        p99_delay_s=total["p99_delay_s"], p_late=total["p_late"], se=se, se_method=method,
        ns3_version=ns3_version(), ns3=info, wall_s=wall)


def write_trace(result: Ns3Result, path: str | os.PathLike[str], station: int = 0) -> Path:
    """One station's frames as a CSV that :func:`foreco.channel.trace.load_delay_trace`
    reads (``seq,send_time,recv_time`` in seconds; empty ``recv_time`` = lost; replications
    one after the other, each shifted by ``duration_s``), written atomically, with the
    scenario, seed and ns-3 version in ``<path>.json``."""
    from foreco._version import __version__
    from foreco.fileio import atomic_write_text

    station = _check_int(station, "station", 0)
    if station >= result.n_stations:
        raise ConfigError(f"'station' must be < n_stations = {result.n_stations}, got "
                          f"{station!r}")
    mine = np.flatnonzero(result.station == station)
    send = result.send_s[mine] + result.replication[mine] * result.duration_s
    order = np.argsort(send, kind="stable")
    mine, send = mine[order], send[order]
    if mine.size < 2:
        raise ConfigError(f"station {station} has {mine.size} frames after the warm-up: "
                          "a trace needs at least 2 (give a longer 'duration_s')")
    lines = ["seq,send_time,recv_time"]
    for k, (i, s) in enumerate(zip(mine, send)):
        d = result.delay_s[i]
        recv = "" if not math.isfinite(d) else repr(float(s + d))
        lines.append(f"{k},{float(s)!r},{recv}")
    target = atomic_write_text(path, "\n".join(lines) + "\n")
    meta = {"foreco_version": __version__, "ns3_version": result.ns3_version,
            "station": station, "scenario": result.scenario(), "summary": {
                k: v for k, v in result.summary().items() if k not in result.scenario()},
            "columns": {"send_time": "s, app send time", "recv_time":
                        "s, ACK received + transport_delay_s; empty = lost"}}
    atomic_write_text(str(path) + ".json", json.dumps(meta, indent=1, default=float))
    return target


__all__ = ["DELIVERED", "MODES", "Ns3Result", "OUTCOMES", "QUEUE_FULL", "RETRY_LIMIT",
           "check_ns3_args", "ns3_available", "ns3_version", "run_ns3", "write_trace"]


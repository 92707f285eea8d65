"""Column access for the table loaders: reading CSV/Parquet columns with row-exact errors.

:class:`_Columns` gives one file's columns by name and converts one at a time, raising
:class:`~foreco.errors.DataError` naming the file, the row (1-based, with the file line for
CSV) and the column; the helpers read time, joint and gripper columns and check the loaders'
shared arguments.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from foreco.data._show import show
from foreco.data.saving import _META_KEY
from foreco.errors import ConfigError, DataError

_TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
_GRIPPER_WORDS = {"open": 0.0, "opened": 0.0, "close": 1.0, "closed": 1.0}


# -- column access --------------------------------------------------------------------------
class _Columns:
    """Named columns of one file; ``numbers(name)`` validates and converts one column."""

    def __init__(self, path: Path, names: Sequence[str], n_rows: int,
                 raw: Callable[[str], Any], line_of: Callable[[int], str]) -> None:
        self.path, self.names, self.n_rows = path, list(names), n_rows
        self._raw, self._line_of = raw, line_of

    def where(self, row: int, name: str) -> str:
        """``"file: row r (line l), column 'c'"`` for 0-based data row ``row``."""
        return f"{self.path}: row {row + 1}{self._line_of(row)}, column '{name}'"

    def require(self, names: Sequence[str]) -> None:
        for name in names:
            if name not in self.names:
                raise DataError(f"{self.path}: missing column '{name}' (columns: {self.names})")

    def cells(self, name: str) -> Any:
        self.require([name])
        return self._raw(name)

    def numbers(self, name: str, integer: bool = False) -> np.ndarray:
        cells = self.cells(name)
        if isinstance(cells, np.ndarray) and cells.dtype.kind in "fiub":
            values = cells.astype(np.int64 if integer and cells.dtype.kind in "iub" else np.float64)
        else:
            values = None
            if integer:
                try:
                    values = np.array(cells, dtype=np.int64)
                except (TypeError, ValueError, OverflowError):
                    values = None
            if values is None:
                try:
                    values = np.array(cells, dtype=np.float64)
                except (TypeError, ValueError):
                    for row, cell in enumerate(cells):
                        try:
                            float(cell)
                        except (TypeError, ValueError):
                            raise DataError(f"{self.where(row, name)}: {cell!r} is not a number") from None
                    raise
        if values.dtype.kind == "f" and not np.all(np.isfinite(values)):
            row = int(np.flatnonzero(~np.isfinite(values))[0])
            raise DataError(f"{self.where(row, name)}: value {show(values[row])} is not finite")
        return values


#: how CSV files are read: UTF-8, a byte order mark (Excel's "CSV UTF-8") skipped
CSV_ENCODING = "utf-8-sig"


def _csv_columns(path: Path) -> _Columns:
    header: list[str] | None = None
    rows: list[list[str]] = []
    lines: list[int] = []
    with open(path, newline="", encoding=CSV_ENCODING) as handle:
        reader = csv.reader(handle)
        try:
            for fields in reader:
                if not fields or all(not f.strip() for f in fields):
                    continue
                if "\x00" in "".join(fields):
                    raise DataError(f"{path}: line {reader.line_num} holds NUL bytes: a binary "
                                    "file, not a CSV text file")
                if header is None:
                    header = [f.strip() for f in fields]
                    continue
                if len(fields) != len(header):
                    raise DataError(f"{path}: row {len(rows) + 1} (line {reader.line_num}) has "
                                    f"{len(fields)} fields, the header has {len(header)}")
                rows.append(fields)
                lines.append(reader.line_num)
        except UnicodeDecodeError as exc:
            after = f" after line {reader.line_num}" if reader.line_num else ""
            raise DataError(f"{path}: not UTF-8 text{after} (byte "
                            f"{exc.object[exc.start:exc.start + 1]!r} cannot be decoded): a "
                            "binary file or another encoding; save it as UTF-8 CSV") from None
        except csv.Error as exc:
            raise DataError(f"{path}: line {reader.line_num} is not valid CSV ({exc})") from None
    if header is None:
        raise DataError(f"{path}: the file is empty (no header, no data rows)")
    if not rows:
        raise DataError(f"{path}: no data rows after the header")
    duplicated = sorted({n for n in header if header.count(n) > 1})
    if duplicated:
        raise DataError(f"{path}: duplicated column name(s) {duplicated} in the header")
    index = {name: k for k, name in enumerate(header)}
    return _Columns(path, header, len(rows),
                    lambda name: [r[index[name]].strip() for r in rows],
                    lambda row: f" (line {lines[row]})")


def _parquet_columns(path: Path) -> tuple[_Columns, dict[str, Any] | None]:
    try:
        import pyarrow.parquet as pq
    except ImportError as error:  # pragma: no cover - pyarrow is a test dependency
        raise ImportError("reading Parquet needs pyarrow: pip install 'foreco[io]' "
                          f"(or pyarrow) to load {path}") from error
    try:
        table = pq.read_table(path)
    except OSError as error:
        raise DataError(f"{path}: not a readable Parquet file ({error})") from None
    if table.num_rows == 0:
        raise DataError(f"{path}: no data rows")

    def raw(name: str) -> np.ndarray:
        column = table.column(name)
        if column.null_count:
            row = int(np.flatnonzero(np.asarray(column.is_null()))[0])
            raise DataError(f"{path}: row {row + 1}, column '{name}': missing value (null)")
        values = column.to_numpy()
        if values.dtype.kind not in "fiub":
            raise DataError(f"{path}: column '{name}' has type {column.type}, expected numbers")
        return values

    stored = None
    meta = table.schema.metadata or {}
    if _META_KEY in meta:
        stored = json.loads(meta[_META_KEY].decode())
    return _Columns(path, table.column_names, table.num_rows, raw, lambda row: ""), stored


# -- shared helpers -------------------------------------------------------------------------
def _times_s(columns: _Columns, name: str, unit: str) -> tuple[np.ndarray, np.ndarray]:
    """Time column in seconds from its first value (strictly increasing), and its intervals.

    Intervals are taken before the conversion to seconds, so integer nanosecond stamps give
    exact intervals.
    """
    if unit not in _TIME_UNITS:
        raise ConfigError(f"'time_unit' must be one of {sorted(_TIME_UNITS)}, got {show(unit)}")
    raw = columns.numbers(name, integer=True)
    steps = np.diff(raw)
    if np.any(steps <= 0):
        row = int(np.flatnonzero(steps <= 0)[0]) + 1
        raise DataError(f"{columns.where(row, name)}: time {show(raw[row])} is not after the "
                        f"previous row's {show(raw[row - 1])} (time must increase)")
    scale = _TIME_UNITS[unit]
    return (raw - raw[0]).astype(np.float64) * scale, steps.astype(np.float64) * scale


def _infer_period(intervals: np.ndarray, columns: _Columns, name: str) -> float:
    if intervals.size < 1:
        raise DataError(f"{columns.path}: column '{name}' has a single row; at least 2 rows are "
                        "needed to infer the period")
    return float(f"{float(np.median(intervals)):.12g}")


def _gripper(columns: _Columns, name: str, as_written: bool = False
             ) -> tuple[np.ndarray, dict[str, float] | None]:
    """Gripper column as 0.0 (open) / 1.0 (closed), and the mapping used when not 0/1.

    ``as_written``: the numbers as they are (a recording file: its gripper may be a position).
    """
    if as_written:
        return columns.numbers(name), None
    cells = columns.cells(name)
    if not isinstance(cells, np.ndarray):
        words = [str(c).lower() for c in cells]
        known = [w in _GRIPPER_WORDS for w in words]
        if all(known):
            return np.array([_GRIPPER_WORDS[w] for w in words]), None
        if 2 * sum(known) > len(known):   # a column of words: blame the first cell that is not
            row = known.index(False)
            first = known.index(True)
            raise DataError(f"{columns.where(row, name)}: {cells[row]!r} is not a gripper state "
                            f"(the column holds words, {cells[first]!r} at row {first + 1}: "
                            f"expected one of {sorted(_GRIPPER_WORDS)})")
    values = columns.numbers(name)
    states = np.unique(values)
    if np.all(np.isin(states, (0.0, 1.0))):
        return values, None
    if states.size > 2:
        raise DataError(f"{columns.path}: column '{name}' must hold two gripper states, found "
                        f"{states.size}: {states[:5].tolist()}")
    mapping = {repr(float(s)): float(k) for k, s in enumerate(states)}
    return (values == states[-1]).astype(np.float64) if states.size == 2 else np.zeros_like(values), mapping


def _joint_matrix(columns: _Columns, names: Sequence[str]) -> np.ndarray:
    return np.column_stack([columns.numbers(n) for n in names]) if names else \
        np.zeros((columns.n_rows, 0))


def _check_gap_args(max_gap_periods: Any, split_gaps: Any = False) -> float:
    try:
        threshold = float(max_gap_periods)
    except (TypeError, ValueError):
        threshold = math.nan
    if isinstance(max_gap_periods, bool) or not math.isfinite(threshold) or threshold <= 0:
        raise ConfigError(f"'max_gap_periods' must be a finite number > 0, got {show(max_gap_periods)}")
    if not isinstance(split_gaps, (bool, np.bool_)):
        raise ConfigError(f"'split_gaps' must be True or False, got {show(split_gaps)}")
    return threshold


def _check_joint_args(n_joints: Any) -> int | None:
    if n_joints is None:
        return None
    if isinstance(n_joints, bool) or not isinstance(n_joints, (int, np.integer)) or n_joints < 1:
        raise ConfigError(f"'n_joints' must be an int >= 1 or None, got {show(n_joints)}")
    return int(n_joints)

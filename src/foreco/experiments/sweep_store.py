"""The results store of an interference sweep: ``spec.json`` and one Parquet file per
finished cell under ``chunks/cell-XXXX.parquet``, written atomically (see
:mod:`foreco.experiments.sweep`)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Iterable, Sequence

from foreco.errors import ConfigError

__all__ = ["SPEC_METADATA_KEY", "chunk_path", "load_results", "load_spec", "pending_cells",
           "prepare_output", "require_pyarrow", "write_chunk"]

#: schema-metadata key of the spec JSON in every chunk
SPEC_METADATA_KEY = b"foreco.sweep.spec"


def chunk_path(output_dir: str | Path, cell_index: int) -> Path:
    """Parquet file of one finished cell."""
    return Path(output_dir) / "chunks" / f"cell-{cell_index:04d}.parquet"


def _schema(spec_text: str):
    import pyarrow as pa

    fields = [("cell_index", pa.int64()), ("robots", pa.int64()), ("t_if_s", pa.float64()),
              ("p_if", pa.float64()), ("repetition", pa.int64()), ("policy", pa.string()),
              ("rmse_mm", pa.float64()), ("max_dev_mm", pa.float64()),
              ("joint_rmse_rad", pa.float64()), ("on_time_fraction", pa.float64()),
              ("late_fraction", pa.float64()), ("lost_fraction", pa.float64()),
              ("longest_miss_run", pa.int64()), ("clipped_fraction", pa.float64()),
              ("limit_violations", pa.int64()), ("arm_rmse_mm", pa.float64()),
              ("arm_max_dev_mm", pa.float64()), ("arm_peak_accel", pa.float64()),
              ("command_peak_accel", pa.float64()), ("run_seed", pa.int64()), ("seed", pa.int64()),
              ("config_hash", pa.string()), ("foreco_version", pa.string())]
    return pa.schema(fields, metadata={SPEC_METADATA_KEY: spec_text.encode()})


def write_chunk(output_dir: str | Path, spec: Any, cell_index: int,
                rows: Sequence[dict[str, Any]]) -> Path:
    """Write one cell's rows atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from foreco.experiments.sweep_spec import spec_json
    from foreco.fileio import atomic_open

    schema = _schema(spec_json(spec))
    table = pa.Table.from_pylist(list(rows), schema=schema)
    path = chunk_path(output_dir, cell_index)
    with atomic_open(path) as handle:
        pq.write_table(table, handle, row_group_size=spec.chunk_size)
    return path


def prepare_output(spec: Any, output_dir: str | Path) -> Path:
    """Create ``output_dir`` with ``spec.json``, or check the one there is the same spec."""
    from foreco.experiments.sweep_spec import spec_hash, spec_json
    from foreco.fileio import atomic_write_text

    out = Path(output_dir)
    path = out / "spec.json"
    if path.is_file():
        try:
            found = json.loads(path.read_text()).get("config_hash")
        except (ValueError, AttributeError) as exc:
            raise ConfigError(f"{str(path)!r} is not a sweep spec.json: {exc}") from exc
        if found != spec_hash(spec):
            raise ConfigError(f"{str(out)!r} holds results of another sweep (config hash "
                              f"{found!r}, this spec is {spec_hash(spec)!r}); use a new "
                              f"--output-dir or the same spec to resume")
    else:
        atomic_write_text(path, spec_json(spec) + "\n")
    (out / "chunks").mkdir(parents=True, exist_ok=True)
    return out


def pending_cells(spec: Any, output_dir: str | Path,
                  cells: Iterable[int] | None = None) -> list[int]:
    """Cells (of ``cells``, default all) whose chunk does not exist yet."""
    wanted = range(spec.n_cells) if cells is None else cells
    return [int(c) for c in wanted if not chunk_path(output_dir, c).is_file()]


def require_pyarrow() -> None:
    """Fail at set-up with the extra to install when pyarrow (the results store) is missing."""
    import importlib.util

    if importlib.util.find_spec("pyarrow") is None:
        raise ConfigError("the sweep stores its results as Parquet and needs pyarrow: "
                          "pip install 'foreco[sweep]'")


def load_results(output_dir: str | Path):
    """Every finished cell as one ``pyarrow.Table``, in cell order (spec in the metadata).

    Chunks written before a column existed (the arm error's) have nulls in it."""
    require_pyarrow()
    import pyarrow as pa
    import pyarrow.parquet as pq

    files = sorted((Path(output_dir) / "chunks").glob("cell-*.parquet"))
    if not files:
        raise FileNotFoundError(f"no sweep results under {str(output_dir)!r}/chunks")
    return pa.concat_tables([pq.read_table(f) for f in files], promote_options="default")


def load_spec(output_dir: str | Path) -> Any:
    """The spec a results folder was made with."""
    from foreco.config import config_from_mapping
    from foreco.experiments.sweep_spec import SweepSpec

    path = Path(output_dir) / "spec.json"
    if not path.is_file():
        raise FileNotFoundError(f"{str(path)!r} does not exist")
    return config_from_mapping(SweepSpec, json.loads(path.read_text())["spec"], str(path))

"""Where the dataset cache lives: the user's cache folder (XDG), resolved when used."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

from foreco.experiments import datasets
from foreco.experiments.datasets import (DatasetConfig, default_cache_dir, operator_dataset,
                                         resolve_cache_dir)


def test_the_test_session_never_uses_the_real_home():
    # tests/conftest.py points XDG_CACHE_HOME at a folder of this session
    assert Path(os.environ["XDG_CACHE_HOME"]).name.startswith("foreco-test-cache-")
    assert default_cache_dir() == Path(os.environ["XDG_CACHE_HOME"]) / "foreco"


def test_default_is_xdg_cache_home_read_when_used(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert default_cache_dir() == tmp_path / "xdg" / "foreco"
    assert resolve_cache_dir(DatasetConfig().cache_dir) == tmp_path / "xdg" / "foreco"
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "other"))   # read at each call
    assert resolve_cache_dir(None) == tmp_path / "other" / "foreco"


def test_without_xdg_or_with_a_relative_one_it_is_home_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    assert default_cache_dir() == tmp_path / "home" / ".cache" / "foreco"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/cache")   # ignored, as the XDG spec says
    assert default_cache_dir() == tmp_path / "home" / ".cache" / "foreco"
    monkeypatch.setenv("XDG_CACHE_HOME", "")
    assert default_cache_dir() == tmp_path / "home" / ".cache" / "foreco"


def test_an_explicit_relative_path_stays_relative(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert resolve_cache_dir(".cache/foreco") == Path(".cache/foreco")
    config = DatasetConfig(n_commands=1000, cache_dir="here")
    operator_dataset("experienced", config)
    assert len(list((tmp_path / "here").glob("experienced-0-*.npz"))) == 1


def test_the_default_config_writes_into_the_xdg_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.chdir(tmp_path)
    config = DatasetConfig(n_commands=1000)
    assert config.cache_dir is None
    first = operator_dataset("inexperienced", config)
    files = list((tmp_path / "xdg" / "foreco").glob("inexperienced-0-*.npz"))
    assert len(files) == 1
    assert not (tmp_path / ".cache").exists()
    again = operator_dataset("inexperienced", config)   # loaded from the cache
    assert (again.q == first.q).all()


def test_sweep_default_cache_is_the_user_folder_and_not_hashed():
    from foreco.experiments.sweep import SweepSpec, quick_spec, spec_hash

    assert SweepSpec().cache_dir is None
    # cache_dir is not science: the default sweep's hash is what it was before the move
    assert spec_hash(SweepSpec()) == "e55d188064d2"
    assert spec_hash(quick_spec()) == "6b44a08b6c9d"
    assert spec_hash(dataclasses.replace(SweepSpec(), cache_dir="/somewhere")) == "e55d188064d2"


def test_datasets_module_does_not_resolve_at_import():
    assert DatasetConfig.__dataclass_fields__["cache_dir"].default is None
    assert not any(isinstance(v, Path) and "foreco" in str(v) for v in vars(datasets).values())

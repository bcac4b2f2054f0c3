"""The mapper reads its environment in one place, once: ``mapper._settings``."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from mapper import ConfigError
from mapper._settings import CHECKOUT, MapperSettings, mapper_settings

ROOT = Path(__file__).resolve().parents[2]


def test_environment_is_parsed_into_typed_settings(tmp_path: Path) -> None:
    s = MapperSettings.from_env(
        {"COGREAL_MODEL_DIR": str(tmp_path / "m"), "COGREAL_BACKGROUND_NICE": "3", "XDG_DATA_HOME": "/x"}
    )
    assert s.model_dir == tmp_path / "m"
    assert s.background_nice == 3
    assert s.models_root == tmp_path / "m"
    d = MapperSettings.from_env({})
    assert (d.model_dir, d.background_nice) == (None, 10)


@pytest.mark.parametrize(("raw", "reason"), [("ten", "not an integer"), ("25", "must be in [0, 19]")])
def test_a_bad_variable_is_a_config_error_naming_it(raw: str, reason: str) -> None:
    with pytest.raises(ConfigError) as err:
        MapperSettings.from_env({"COGREAL_BACKGROUND_NICE": raw})
    assert err.value.field == "COGREAL_BACKGROUND_NICE"
    assert reason in err.value.reason


def test_model_dir_falls_back_to_the_checkout_then_the_platform_dir(tmp_path: Path) -> None:
    checkout = MapperSettings(data_dir=tmp_path / "data", checkout=tmp_path / "repo")
    assert checkout.models_root == tmp_path / "repo" / "var" / "models"
    wheel = MapperSettings(data_dir=tmp_path / "data", checkout=None)  # a non-editable install
    assert wheel.models_root == tmp_path / "data" / "models"
    assert MapperSettings.from_env({"XDG_DATA_HOME": str(tmp_path)}).data_dir == tmp_path / "cogreal"


def test_this_checkout_is_found_and_the_settings_are_read_once() -> None:
    assert CHECKOUT == ROOT
    assert mapper_settings() is mapper_settings()


def test_no_other_mapper_module_reads_the_environment() -> None:
    allowed = {
        "mapper/_settings.py",  # the one reader
        "mapper/semantics/_process.py",  # hands the environment on to its child process
    }
    readers = {
        str(p.relative_to(ROOT))
        for p in (ROOT / "mapper").rglob("*.py")
        if re.search(r"os\.environ|os\.getenv|os\.putenv", p.read_text())
    }
    assert readers <= allowed, sorted(readers - allowed)
    setdefault = [str(p) for p in (ROOT / "mapper").rglob("*.py") if "environ.setdefault" in p.read_text()]
    assert setdefault == []

"""Config files: one-line errors naming the key and the file."""

from __future__ import annotations

import pytest
import yaml

from ehfls_ros.core.config import load_controllers, load_experiment, load_rig
from ehfls_ros.core.errors import ConfigError
from ehfls_ros.core.params import config_dir


def _edited(tmp_path, name, edit):
    data = yaml.safe_load((config_dir() / name).read_text())
    edit(data)
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def test_shipped_configs_load():
    assert load_rig("rig").effects.spool_dynamics
    assert not load_rig("ideal").effects.spool_dynamics
    assert load_experiment().reference.frequency == 15.0
    assert load_controllers().gains("pid_vf").kp > 0


def test_misspelled_key(tmp_path):
    def edit(d):
        d["load_cylinder"]["bulk_modulos"] = d["load_cylinder"].pop("bulk_modulus")
    path = _edited(tmp_path, "rig.yaml", edit)
    with pytest.raises(ConfigError, match=r"rig\.yaml:load_cylinder\.bulk_modulos: unknown key"):
        load_rig(path=path)


def test_missing_key(tmp_path):
    path = _edited(tmp_path, "rig.yaml", lambda d: d["valve"].pop("rated_flow"))
    with pytest.raises(ConfigError, match=r"valve\.rated_flow: missing key"):
        load_rig(path=path)


def test_ill_typed_key(tmp_path):
    def edit(d):
        d["nafbc"]["k1"] = "fast"
    path = _edited(tmp_path, "controllers.yaml", edit)
    with pytest.raises(ConfigError, match=r"controllers\.yaml:nafbc\.k1: expected a number"):
        load_controllers(path)


def test_out_of_range_value(tmp_path):
    def edit(d):
        d["load_cylinder"]["moving_mass"] = -5.0
    path = _edited(tmp_path, "rig.yaml", edit)
    with pytest.raises(ConfigError, match=r"moving_mass must be >= "):
        load_rig(path=path)


def test_not_yaml(tmp_path):
    path = tmp_path / "rig.yaml"
    path.write_text("a: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_rig(path=path)


def test_scientific_notation_without_dot_is_a_number(tmp_path):
    def edit(d):
        d["load_cylinder"]["bulk_modulus"] = "__X__"
    path = _edited(tmp_path, "rig.yaml", edit)
    path.write_text(path.read_text().replace("__X__", "1e9"))
    assert load_rig(path=path).load_cylinder.bulk_modulus == 1e9


def test_unknown_preset():
    with pytest.raises(ConfigError, match="preset must be one of"):
        load_rig("fancy")

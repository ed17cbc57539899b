"""Plant-config validation: defaults, the documented example, and clear errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from pydantic import BaseModel

from hardware.errors import ConfigError
from hardware.plant import PlantConfig, load_plant_config

ROOT = Path(__file__).resolve().parents[2]


def write(tmp_path: Path, data: object) -> Path:
    path = tmp_path / "plant.json"
    path.write_text(json.dumps(data) if not isinstance(data, str) else data)
    return path


def test_packaged_default_equals_the_model_defaults() -> None:
    assert load_plant_config(None) == PlantConfig()
    assert load_plant_config(None).config_hash() == PlantConfig().config_hash()


def test_documented_example_loads_and_differs_from_the_default() -> None:
    example = load_plant_config(ROOT / "docs" / "examples" / "plant-config.json")
    assert example.config_hash() != PlantConfig().config_hash()


def test_hash_is_canonical_and_tracks_changes(tmp_path: Path) -> None:
    data = PlantConfig().model_dump(mode="json")
    reordered = dict(reversed(list(data.items())))
    assert load_plant_config(write(tmp_path, reordered)).config_hash() == (
        PlantConfig().config_hash())
    data["gravity"]["tilt_deg"] = 4.0
    assert load_plant_config(write(tmp_path, data)).config_hash() != PlantConfig().config_hash()


def test_partial_file_keeps_the_other_defaults(tmp_path: Path) -> None:
    config = load_plant_config(write(tmp_path, {"sensor": {"noise_sigma_kpa": 0.5}}))
    assert config.sensor.noise_sigma_kpa == 0.5
    assert config.pump == PlantConfig().pump


def test_unknown_key_names_file_and_field(tmp_path: Path) -> None:
    path = write(tmp_path, {"pump": {"kp_per_s": 5.0, "turbo": True}})
    with pytest.raises(ConfigError, match=r"plant\.json.*pump\.turbo.*Extra inputs"):
        load_plant_config(path)


def test_out_of_range_names_field(tmp_path: Path) -> None:
    path = write(tmp_path, {"gravity": {"tilt_deg": 75.0}})
    with pytest.raises(ConfigError, match=r"plant\.json.*gravity\.tilt_deg.*less than or equal"):
        load_plant_config(path)


def test_cross_field_checks(tmp_path: Path) -> None:
    too_wide = {"hysteresis": {"max_play_radius_kpa": 20.0}}
    with pytest.raises(ConfigError, match="max_play_radius_kpa must be at most a quarter"):
        load_plant_config(write(tmp_path, too_wide))
    unequal = {"creep": {"amplitudes": [0.1], "time_constants_s": [1.0, 5.0]}}
    with pytest.raises(ConfigError, match=r"creep.*same length"):
        load_plant_config(write(tmp_path, unequal))


def test_bad_json_names_file_and_position(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"plant\.json is not valid JSON \(line 2"):
        load_plant_config(write(tmp_path, '{"pump":\n {"kp_per_s": }}'))


def test_missing_file_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read plant config"):
        load_plant_config(tmp_path / "absent.json")


def _field_names(model: type[BaseModel], prefix: str = "") -> list[str]:
    names = []
    for name, field in model.model_fields.items():
        annotation = field.annotation
        if isinstance(annotation, type) and issubclass(annotation, BaseModel):
            names += _field_names(annotation, f"{prefix}{name}.")
        else:
            names.append(f"{prefix}{name}")
    return names


def test_every_field_is_documented_with_its_default() -> None:
    doc = (ROOT / "docs" / "plant-config.md").read_text()
    defaults = PlantConfig().model_dump(mode="json")
    names = _field_names(PlantConfig)
    assert len(names) > 40
    for name in names:
        section, field = name.split(".")
        row = next((line for line in doc.splitlines() if line.startswith(f"| `{name}` |")), None)
        assert row is not None, f"{name} missing from docs/plant-config.md"
        assert json.dumps(defaults[section][field]) in row.replace("`", ""), name

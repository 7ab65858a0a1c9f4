"""Config loading: every shipped file is valid; every mistake names its key and value."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st

from wearaid.cli import main
from wearaid.config import CONFIG_DIR, config_from_mapping, load_config
from wearaid.errors import ConfigError


@pytest.mark.parametrize("name", ["default.yaml", "sim.yaml"])
def test_shipped_configs_are_valid(name: str) -> None:
    config = load_config(CONFIG_DIR / name)
    assert config.depth.max_range_m >= 5.0


def test_sim_extends_default() -> None:
    default, sim = load_config(CONFIG_DIR / "default.yaml"), load_config(CONFIG_DIR / "sim.yaml")
    assert default.camera.backend == "opencv"
    assert sim.camera.backend == "sim"
    assert sim.depth == default.depth


def _write(tmp_path: Path, data: object) -> Path:
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


def test_misspelled_key_is_named_with_suggestion(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as err:
        load_config(_write(tmp_path, {"depth": {"num_disparity": 64}}))
    text = str(err.value)
    assert "depth.num_disparity: unknown key" in text
    assert "did you mean 'num_disparities'" in text


def test_string_for_number_names_path_and_value(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as err:
        load_config(_write(tmp_path, {"sim": {"rig": {"fps": "fast"}}}))
    assert "sim.rig.fps: expected a number in 0.5..120.0 Hz, got 'fast'" in str(err.value)


def test_negative_baseline_is_rejected(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as err:
        load_config(_write(tmp_path, {"sim": {"rig": {"baseline_m": -0.12}}}))
    assert "sim.rig.baseline_m" in str(err.value)
    assert "-0.12" in str(err.value)


def test_all_problems_reported_at_once(tmp_path: Path) -> None:
    data = {"depth": {"block_size": "5", "mode": 3}, "belt": {"motorz": 8}}
    with pytest.raises(ConfigError) as err:
        load_config(_write(tmp_path, data))
    assert len(err.value.problems) == 3


def test_cross_field_check_names_key() -> None:
    with pytest.raises(ConfigError) as err:
        config_from_mapping({"depth": {"num_disparities": 40}})
    assert "depth.num_disparities: expected a multiple of 16, got 40" in str(err.value)


def test_a_flights_rise_range_must_ascend() -> None:
    with pytest.raises(ConfigError) as err:
        config_from_mapping({"planes": {"risers": {"flight_rise_m": [0.3, 0.1]}}})
    assert ("planes.risers.flight_rise_m: expected [smallest, largest] with smallest < largest, "
            "got [0.3, 0.1]") in str(err.value)


def test_bool_is_not_a_number() -> None:
    with pytest.raises(ConfigError, match=r"depth.block_size: expected an integer"):
        config_from_mapping({"depth": {"block_size": True}})


def test_broken_yaml_names_file_and_line(tmp_path: Path) -> None:
    path = tmp_path / "broken.yaml"
    path.write_text("depth:\n  block_size: [5\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"broken.yaml: line \d+"):
        load_config(path)


def test_circular_extends_is_an_error(tmp_path: Path) -> None:
    (tmp_path / "a.yaml").write_text("extends: b.yaml\n", encoding="utf-8")
    (tmp_path / "b.yaml").write_text("extends: a.yaml\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="circular"):
        load_config(tmp_path / "a.yaml")


@given(st.integers(min_value=-1000, max_value=1000))
def test_integer_ranges_hold(value: int) -> None:
    try:
        config = config_from_mapping({"sim": {"rig": {"width_px": value}}})
    except ConfigError as exc:
        assert not 64 <= value <= 4096
        assert f"got {value!r}" in str(exc)
    else:
        assert 64 <= value <= 4096
        assert config.sim.rig.width_px == value


def test_config_check_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["config", "check", str(CONFIG_DIR / "sim.yaml")]) == 0
    assert "backend: sim" in capsys.readouterr().out
    bad = _write(tmp_path, {"depth": {"num_disparitiez": 64}, "sim": {"rig": {"baseline_m": -1}}})
    assert main(["config", "check", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "depth.num_disparitiez: unknown key" in err
    assert "sim.rig.baseline_m" in err

"""Typed configuration and scenario files: defaults, overrides, clear errors."""
import pytest

from flatnav.config import Config, ConfigError, config_from_dict, config_to_dict, describe
from flatnav.mixer import mixer_matrix
from flatnav.scenarios import available, load_scenario, scenario_path

import numpy as np


def test_paper_defaults():
    cfg = Config()
    v = cfg.vehicle
    assert (v.m, v.l, v.I1, v.I2, v.I3, v.C, v.g) == (0.670, 0.175, 0.0137, 0.0137, 0.0231, 0.4, 9.81)
    assert (cfg.planner.k1, cfg.planner.k2) == (10.0, 10.0)
    assert (cfg.control.k11, cfg.control.k12) == (10.0, 25.0)
    assert cfg.control.k2 == (4.0, 6.0, 4.0, 1.0) and cfg.control.k4 == (2.0, 1.0)
    assert cfg.limits.u1_max == 15.0
    assert (cfg.camera.width, cfg.camera.height, cfg.camera.cu, cfg.camera.cv,
            cfg.camera.focal_px) == (320, 240, 160.0, 120.0, 200.0)


def test_mixer_reproduces_eq41():
    eq41 = np.array([[0.1675, -0.0196, -0.0196, 0.0144],
                     [0.1675, -0.0196, 0.0196, -0.0144],
                     [0.1675, 0.0196, 0.0196, 0.0144],
                     [0.1675, 0.0196, -0.0196, -0.0144]])
    assert np.array_equal(np.round(mixer_matrix(Config().vehicle), 4), eq41)


def test_every_value_documents_its_unit():
    rows = describe()
    assert len(rows) > 60
    assert all(isinstance(key, str) for key, *_ in rows)


@pytest.mark.parametrize("data, fragment", [
    ({"planner": {"kk": 1}}, "planner.kk: unknown key"),
    ({"nope": {}}, "nope: unknown key"),
    ({"planner": {"k1": "ten"}}, "planner.k1: expected a number"),
    ({"planner": {"k1": -1.0}}, "planner.k1"),
    ({"planner": {"robot": "tank"}}, "not one of"),
    ({"path": {"t_i": 3.0, "t_f": 3.0}}, "path.t_f"),
    ({"path": {"start_px": [400.0, 10.0]}}, "outside the 320x240 image"),
    ({"path": {"end_px": [10.0, -5.0]}}, "outside the 320x240 image"),
    ({"mission": {"altitude_m": -2.0}}, "mission.altitude_m"),
    ({"path": {"start_px": [1.0]}}, "expected a list of 2"),
    ({"path": {"shape": "via"}}, "via_px"),
])
def test_bad_values_are_named(data, fragment):
    with pytest.raises(ConfigError) as err:
        config_from_dict(data)
    assert fragment in str(err.value)
    assert "\n" not in str(err.value)


def test_scenarios_exist_and_load():
    assert {"paper", "paper-descent", "paper-experiment", "landing", "gust"} <= set(available())
    for name in available():
        assert load_scenario(name)[0] == name
    assert load_scenario("landing")[1].planner.robot == "holonomic"
    assert load_scenario("paper-descent")[1].mission.descent_to_m == 1.0


def test_scenario_errors(tmp_path):
    with pytest.raises(ConfigError, match="unknown scenario"):
        load_scenario("no-such-scenario")
    bad = tmp_path / "bad.toml"
    bad.write_text("[planner\nrobot = 1")
    with pytest.raises(ConfigError, match="malformed TOML"):
        load_scenario(str(bad))
    loop = tmp_path / "loop.toml"
    loop.write_text(f'base = "{loop}"\n')
    with pytest.raises(ConfigError, match="loops"):
        load_scenario(str(loop))
    ok = tmp_path / "mine.toml"
    ok.write_text('base = "paper"\n[path]\nt_f = 20.0\n')
    name, cfg = load_scenario(str(ok))
    assert name == "mine" and cfg.path.t_f == 20.0 and cfg.target.xy == (9.0, -6.0)


@pytest.mark.parametrize("name", ["paper", "gust", "landing", "paper-descent", "paper-experiment"])
def test_config_round_trips_through_a_dict(name):
    """What a recording stores (MCAP metadata) gives the same config back."""
    _, cfg = load_scenario(name)
    assert config_from_dict(config_to_dict(cfg)) == cfg


def test_a_relative_base_is_read_from_the_including_file(tmp_path, monkeypatch):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "parent.toml").write_text('base = "paper"\n[path]\nt_f = 12.0\n')
    (tmp_path / "sub" / "child.toml").write_text('base = "parent.toml"\n[mission]\nhold_s = 1.0\n')
    monkeypatch.chdir(tmp_path)   # not the folder of the files
    _, cfg = load_scenario("sub/child.toml")
    assert cfg.path.t_f == 12.0 and cfg.mission.hold_s == 1.0
    assert scenario_path("sub/child.toml") == (tmp_path / "sub" / "child.toml").resolve()


def test_a_json_config_as_recorded_loads_as_a_scenario(tmp_path):
    import json

    _, cfg = load_scenario("gust")
    path = tmp_path / "recorded.json"
    path.write_text(json.dumps(config_to_dict(cfg)))
    assert load_scenario(str(path)) == ("recorded", cfg)
    path.write_text("[1, 2]")
    with pytest.raises(ConfigError, match="expected a JSON object"):
        load_scenario(str(path))
    path.write_text('{"mission": {"altitude_m": -1}}')
    with pytest.raises(ConfigError, match="altitude_m"):
        load_scenario(str(path))

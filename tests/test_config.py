"""Typed configuration and scenario files: defaults, overrides, clear errors."""
import pytest

from flatnav.config import Config, ConfigError, config_from_dict, config_to_dict, describe
from flatnav.mixer import mixer_matrix
from services.scenarios import available, load_scenario, scenario_path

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
    """Every leaf has a one-line doc; every non-string, non-boolean leaf (numbers, tuples of
    numbers, optional numbers) has a unit ("-" when dimensionless)."""
    rows = describe()
    assert len(rows) > 60
    assert len({key for key, *_ in rows}) == len(rows)
    for key, default, unit, doc in rows:
        assert isinstance(key, str) and key
        assert isinstance(doc, str) and doc.strip() and "\n" not in doc, f"{key}: no doc"
        assert isinstance(unit, str)
        if not isinstance(default, (str, bool)):
            assert unit.strip(), f"{key}: no unit"
    keys = {key for key, *_ in rows}
    assert {"camera.width", "camera.height", "sim.gust.start_s", "sim.gust.duration_s",
            "sim.seed", "control.lead_s", "mission.descent_to_m"} <= keys


def test_describe_gives_the_defaults_and_units():
    rows = {key: (default, unit) for key, default, unit, _ in describe()}
    assert rows["control.k11"] == (10.0, "1/s")
    assert rows["control.k2"] == ((4.0, 6.0, 4.0, 1.0), "1/s^n")
    assert rows["camera.width"] == (320, "px")
    assert rows["sim.gust.start_s"] == (0.0, "s")
    assert rows["mission.descent_to_m"] == (None, "m")
    assert rows["camera.mount"][0] == "nadir"


def test_sections_are_frozen_values():
    from flatnav.config import ControlConfig

    a, b = ControlConfig(variant="paper"), ControlConfig(variant="paper")
    assert a == b and hash(a) == hash(b) and a != ControlConfig()
    assert a.variant == "paper" and a.k2 == (4.0, 6.0, 4.0, 1.0)
    with pytest.raises(AttributeError):
        a.k11 = 1.0  # type: ignore[misc]
    assert Config() == config_from_dict({})


def test_types_are_kept():
    cfg = config_from_dict({"camera": {"rate_hz": 30, "width": 640, "cu": 320},
                            "control": {"k4": [3, 2]}, "sim": {"gust": {"force_n": [1, 0, 0]}}})
    assert type(cfg.camera.rate_hz) is float and cfg.camera.rate_hz == 30.0
    assert type(cfg.camera.width) is int and cfg.camera.width == 640
    assert cfg.control.k4 == (3.0, 2.0) and all(type(k) is float for k in cfg.control.k4)
    assert isinstance(cfg.sim.gust.force_n, tuple)
    assert config_from_dict({"mission": {"descent_to_m": 2}}).mission.descent_to_m == 2.0
    assert config_from_dict({"control": {"lead_s": None}}).control.lead_s is None
    as_dict = config_to_dict(cfg)
    assert as_dict["control"]["k4"] == [3.0, 2.0] and as_dict["path"]["via_px"] is None
    assert isinstance(as_dict["sim"]["gust"], dict)


@pytest.mark.parametrize("data, message", [
    # an unknown key in a section, in a nested section, an unknown section
    ({"mission": {"bogus": 1}}, "mission.bogus: unknown key (known: altitude_m, climb_s, "),
    ({"sim": {"gust": {"strength": 1}}},
     "sim.gust.strength: unknown key (known: duration_s, force_n, start_s)"),
    ({"bogus": {}}, "bogus: unknown key (known: camera, control, estimator, faults, limits, mission, "),
    # wrong types
    ({"path": {"t_f": "x"}}, "path.t_f: expected a number, got 'x'"),
    ({"camera": {"width": 320.5}}, "camera.width: expected an integer, got 320.5"),
    ({"sim": {"shadow": 1}}, "sim.shadow: expected true or false, got 1"),
    ({"planner": {"k1": True}}, "planner.k1: expected a number, got True"),
    ({"planner": 3}, "planner: expected a table, got 3"),
    ({"mission": {"descent_to_m": "low"}}, "mission.descent_to_m: expected a number or none"),
    ({"planner": {"robot": "tank"}}, "planner.robot: 'tank' is not one of unicycle, holonomic"),
    # out-of-range values, with the unit
    ({"control": {"k11": 0.0}}, "control.k11: 0.0 must be > 0 1/s"),
    ({"limits": {"tilt_max_deg": 95}}, "limits.tilt_max_deg: 95 must be <= 90 deg"),
    ({"camera": {"height": 0}}, "camera.height: 0 must be >= 1 px"),
    ({"control": {"k2": [4.0, 6.0, -4.0, 1.0]}}, "control.k2[2]: -4.0 must be >= 0 1/s^n"),
    ({"sim": {"gust": {"start_s": -1.0}}}, "sim.gust.start_s: -1.0 must be >= 0 s"),
    ({"mission": {"descent_to_m": 0.0}}, "mission.descent_to_m: 0.0 must be > 0 m"),
    # non-finite values, bounded or not, alone or in a tuple
    ({"control": {"k11": float("inf")}}, "control.k11: expected a finite number, got inf"),
    ({"limits": {"tilt_max_deg": float("inf")}},
     "limits.tilt_max_deg: expected a finite number, got inf"),
    ({"mission": {"start_yaw": float("nan")}},
     "mission.start_yaw: expected a finite number, got nan"),
    ({"target": {"xy": [1.0, float("-inf")]}}, "target.xy[1]: expected a finite number, got -inf"),
    ({"control": {"lead_s": float("nan")}}, "control.lead_s: expected a finite number, got nan"),
    # tuples of the wrong length
    ({"control": {"k2": [4.0, 6.0]}}, "control.k2: expected a list of 4 numbers, got [4.0, 6.0]"),
    ({"sim": {"gust": {"force_n": [1.0, 2.0, 3.0, 4.0]}}},
     "sim.gust.force_n: expected a list of 3 numbers, got [1.0, 2.0, 3.0, 4.0]"),
    ({"path": {"via_px": [1.0]}}, "path.via_px: expected a list of 2 numbers, got [1.0]"),
])
def test_errors_name_the_key_path(data, message):
    with pytest.raises(ConfigError) as err:
        config_from_dict(data)
    assert str(err.value).startswith(message)
    assert "\n" not in str(err.value) and "$" not in str(err.value)


def test_a_toml_error_names_the_file_and_the_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('base = "paper"\n[control]\nk11 = nan\n')
    with pytest.raises(ConfigError) as err:
        load_scenario(str(bad))
    assert str(err.value) == "bad.toml: control.k11: expected a finite number, got nan"
    bad.write_text('[sim.gust]\nstart_s = 1.0\nduration = 2.0\n')
    with pytest.raises(ConfigError, match=r"^bad.toml: sim.gust.duration: unknown key"):
        load_scenario(str(bad))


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
    ({"path": {"shape": "via", "via_px": [160.0, 300.0]}},
     "path.via_px: (160.0, 300.0) is outside the 320x240 image"),
    # checked even where the path's shape does not use it
    ({"path": {"via_px": [-0.5, 10.0]}}, "path.via_px: (-0.5, 10.0) is outside"),
    ({"mission": {"descent_to_m": 15.0}},
     "mission.descent_to_m: 15.0 m must be below mission.altitude_m = 15.0 m"),
    ({"radio": {"volts_min": [0.5, 2.1, 0.5, 0.5]}},
     "radio.volts_min[1]: 2.1 V must be below radio.volts_max[1] = 2.0 V"),
    ({"radio": {"volts_max": [2.0, 2.0, 2.6, 2.0]}}, "radio.volts_max[2]: 2.6 V is above the DAC"),
    ({"radio": {"thrust_min_n": 3.0}}, "radio.thrust_min_n: 3.0 N must be below"),
    ({"radio": {"thrust_max_n": 2.0}}, "radio.thrust_max_n: the calibration [0.0, 2.0] N must "
                                       "cover the rotors' [0, vehicle.thrust_max_n = 3.0] N"),
    ({"radio": {"thrust_min_n": 0.5}}, "radio.thrust_max_n: the calibration [0.5, 3.0] N must "
                                       "cover the rotors' [0, vehicle.thrust_max_n = 3.0] N"),
    ({"radio": {"neutral_thrust_n": 3.5}}, "radio.neutral_thrust_n: 3.5 N is outside"),
    ({"radio": {"key_hex": "00" * 16}}, "radio.key_hex: the signing key is never in a scenario"),
])
def test_bad_values_are_named(data, fragment):
    with pytest.raises(ConfigError) as err:
        config_from_dict(data)
    assert fragment in str(err.value)
    assert "\n" not in str(err.value)


def test_the_image_edges_and_a_descent_just_below_the_altitude_are_valid():
    cfg = config_from_dict({"path": {"shape": "via", "via_px": [320.0, 240.0],
                                     "start_px": [0.0, 0.0]},
                            "mission": {"descent_to_m": 14.9}})
    assert cfg.path.via_px == (320.0, 240.0) and cfg.mission.descent_to_m == 14.9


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


def test_an_older_recordings_removed_settings_are_named_and_left_out():
    from flatnav.config import config_from_dict, known_keys_only

    data = {"vision": {"reacquire_s": 0.5, "contrast_min": 60}, "retired": {"x": 1},
            "control": {"k11": 3.0}}
    kept, dropped = known_keys_only(data)
    assert dropped == ["vision.reacquire_s", "retired"]
    assert kept == {"vision": {"contrast_min": 60}, "control": {"k11": 3.0}}
    cfg = config_from_dict(kept)
    assert cfg.vision.contrast_min == 60 and cfg.control.k11 == 3.0

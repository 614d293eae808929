"""Configuration loading: every shipped file loads; every malformed file or override fails with its key."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from rig.config import ConfigError, load_config

from .conftest import CONFIGS


@pytest.mark.parametrize("name", ["mock.toml", "rig.toml"])
def test_shipped_configs_load(name):
    config = load_config(CONFIGS / name)
    assert config.plant.friction.coulomb_n == 70.0
    assert config.plant.tyre.damping_ns_m == 50.0


@pytest.mark.parametrize("profile", sorted(p.stem for p in (CONFIGS / "profiles").glob("*.toml")))
def test_every_profile_loads(profile):
    config = load_config(CONFIGS / "mock.toml", profile=profile)
    assert config.profile.kind in ("sine", "stepped_sine", "chirp", "road", "multisine")


def test_stable_keys_exist_and_override():
    config = load_config(CONFIGS / "mock.toml", [
        "plant.friction.coulomb_n=0", "plant.friction.stribeck_n=0", "plant.tyre.damping_ns_m=0",
        "profile.frequencies_hz=[1.0,4.5]", "profile.amplitude_m=0.003", "profile.settle_s=3",
        "profile.measure_s=1.5"], profile="stepped")
    assert config.plant.friction.coulomb_n == 0.0
    assert config.plant.friction.stribeck_n == 0.0
    assert config.plant.tyre.damping_ns_m == 0.0
    assert config.profile.frequencies_hz == [1.0, 4.5]
    assert (config.profile.amplitude_m, config.profile.settle_s, config.profile.measure_s) == (0.003, 3.0, 1.5)


def test_resolved_config_round_trips_through_toml():
    import tomllib

    from rig.config import build_config

    config = load_config(CONFIGS / "mock.toml", ["plant.tyre.damping_ns_m=12.5"])
    again = build_config(tomllib.loads(config.to_toml()), {}, "round-trip")
    assert again.to_dict() == config.to_dict()


BAD_OVERRIDES = [
    ("plant.friction.coulomb_n=-1", "plant.friction.coulomb_n", ">= 0"),
    ("plant.friction.coulombn=1", "plant.friction.coulombn", "unknown key"),
    ("plant.friction.coulomb_n=true", "plant.friction.coulomb_n", "expected a number"),
    ("plant.friction.coulomb_n=\"70\"", "plant.friction.coulomb_n", "expected a number"),
    ("plant.friction.coulomb_n=nan", "plant.friction.coulomb_n", "finite"),
    ("plant.substeps=1.5", "plant.substeps", "integer"),
    ("plant.substeps=0", "plant.substeps", ">= 1"),
    ("plant.sprung_mass_kg=0", "plant.sprung_mass_kg", "> 0"),
    ("plant.damper.velocity_m_s=[0.0,-1.0,2.0,3.0,4.0]", "plant.damper.velocity_m_s", "strictly increasing"),
    ("plant.damper.force_min_n=[-1.0,2.0]", "plant.damper.force_min_n", "as many values"),
    ("plant.damper.force_max_n=[-300.0,-100.0,0.0,100.0,300.0]", "plant.damper.force_max_n", "at least as large"),
    ("plant.damper.force_min_n=[-390.0,-150.0,10.0,150.0,390.0]", "plant.damper.force_min_n", "through 0 N"),
    ("plant.spring.force_n=[-2000.0,-1500.0,0.0,1250.0,1000.0]", "plant.spring.force_n", "non-decreasing"),
    ("plant.spring.deflection_m=[0.1,0.2,0.3,0.4,0.5]", "plant.spring.deflection_m", "include zero"),
    ("plant.tyre=3", "plant.tyre", "expected a table"),
    ("session.backend=foo", "session.backend", "one of 'mock', 'rig'"),
    ("session.sample_rate_hz=-1000", "session.sample_rate_hz", ">= 50"),
    ("nosection.x=1", "nosection", "unknown section"),
    ("profile.kind=square", "profile.kind", "one of"),
    ("profile.kind=[1]", "profile.kind", "one of"),  # found by rig fuzz: a list is no kind
    ("profile.frequencies_hz=[1.0,2.0,3.0]", "profile.frequencies_hz", "one value per entry of times_s"),
    ("profile.interpolation=cubic", "profile.interpolation", "one of 'linear', 'log'"),
    ("profile.times_s=[1.0,40.0]", "profile.times_s", "start at 0"),
    ("noequals", "noequals", "section.key=value"),
    ("plant.friction.coulomb_n=[1,", "plant.friction.coulomb_n", "not valid TOML"),
    ("controller.passive_level=1.5", "controller.passive_level", "<= 1"),
]


@pytest.mark.parametrize(("override", "key", "expected"), BAD_OVERRIDES)
def test_bad_override_names_its_key(override, key, expected):
    with pytest.raises(ConfigError) as info:
        load_config(CONFIGS / "mock.toml", [override])
    assert info.value.source == "--set"
    assert info.value.key == key
    assert expected in info.value.message


def test_stepped_sine_window_too_short_is_caught():
    with pytest.raises(ConfigError) as info:
        load_config(CONFIGS / "mock.toml", ["profile.measure_s=0.1"], profile="stepped")
    assert info.value.key == "profile.measure_s"
    assert "whole period" in info.value.message


BAD_FILES = [
    ("not toml at all = = =", "", "not valid TOML"),
    ("[plant]\nsprung_mass = 365.0\n", "plant.sprung_mass", "unknown key"),
    ("[plant.tyre]\nstiffness_n_m = -5.0\n", "plant.tyre.stiffness_n_m", "> 0"),
    ("[plant.damper]\nvalve_time_constant_s = \"fast\"\n", "plant.damper.valve_time_constant_s", "a number"),
    ("[plant.spring]\ndeflection_m = [0.0, -0.01]\nforce_n = [0.0, -250.0]\n", "plant.spring.deflection_m",
     "strictly increasing"),
    ("[profile]\nkind = \"road\"\nroad_class = \"Z\"\n", "profile.road_class", "one of"),
    ("[profile]\nkind = \"stepped_sine\"\nfrequencies_hz = []\n", "profile.frequencies_hz", "at least one"),
    ("[profile]\nkind = \"chirp\"\nstart_hz = 5.0\nstop_hz = 5.0\n", "profile.stop_hz", "must differ"),
    ("[profile]\nkind = \"road\"\nmin_frequency_hz = 10.0\nmax_frequency_hz = 5.0\n", "profile.max_frequency_hz",
     "above"),
    ("include = 5\n", "include", "list of file paths"),
    ("include = [\"missing.toml\"]\n", "", "file not found"),
    ("[session]\nduration_s = -3.0\n", "session.duration_s", ">= 0"),
]


@pytest.mark.parametrize(("text", "key", "expected"), BAD_FILES)
def test_bad_file_names_file_and_key(tmp_path, text, key, expected):
    path = tmp_path / "bad.toml"
    # a bad file that holds tables includes the good configuration first, so only its own mistake
    # can fail; the others (bad TOML, bad include) stand alone
    standalone = text.startswith(("include", "not toml"))
    path.write_text(text if standalone else f"include = [{str(CONFIGS / 'mock.toml')!r}]\n" + text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert info.value.key == key
    assert expected in info.value.message
    if expected != "file not found":
        assert Path(info.value.source).name == "bad.toml"


def test_include_cycle_is_caught(tmp_path):
    (tmp_path / "a.toml").write_text('include = ["b.toml"]\n')
    (tmp_path / "b.toml").write_text('include = ["a.toml"]\n')
    with pytest.raises(ConfigError, match="includes itself"):
        load_config(tmp_path / "a.toml")


def test_unknown_profile_name_lists_the_known_ones():
    with pytest.raises(ConfigError, match="stepped"):
        load_config(CONFIGS / "mock.toml", profile="no-such-profile")


def test_missing_config_file():
    with pytest.raises(ConfigError, match="file not found"):
        load_config("/nonexistent/rig.toml")


def test_override_of_a_profile_key_reports_the_profile_file(tmp_path):
    profile = tmp_path / "p.toml"
    profile.write_text(textwrap.dedent("""
        [profile]
        kind = "stepped_sine"
        frequencies_hz = [1.0]
        amplitude_m = -0.001
    """))
    with pytest.raises(ConfigError) as info:
        load_config(CONFIGS / "mock.toml", profile=str(profile))
    assert info.value.key == "profile.amplitude_m"
    assert Path(info.value.source).name == "p.toml"


def test_the_mock_devices_rank_below_the_loop_they_serve():
    config = load_config(CONFIGS / "mock.toml")
    assert 0 < config.emulator.realtime_priority < config.run.realtime_priority
    # with the loop at normal scheduling the devices may still keep theirs (real devices never wait)
    assert load_config(CONFIGS / "mock.toml", ["run.realtime_priority=0"]).emulator.realtime_priority == 40
    with pytest.raises(ConfigError, match="below run.realtime_priority"):
        load_config(CONFIGS / "mock.toml", ["run.realtime_priority=30"])


def test_a_switching_schedule_needs_one_set_per_amplitude(tmp_path):
    import pytest as _pytest

    from rig.config import ConfigError, load_config

    base = ["controller.switching.source=\"config\"", "controller.switching.amplitudes_m=[0.001,0.005]"]
    with _pytest.raises(ConfigError, match="by_amplitude"):
        load_config(None, base + ["controller.switching.safety_by_amplitude_hz=[[1.7,10.6]]"])
    ok = base + [f"controller.switching.{c}_by_amplitude_hz=[[1.7,10.6],[1.6,10.6]]" for c in
                 ("safety", "comfort", "travel")] + [f"controller.switching.{c}_first_by_amplitude=[\"max\",\"max\"]"
                                                     for c in ("safety", "comfort", "travel")]
    cfg = load_config(None, ok)
    assert cfg.controller.switching.safety_by_amplitude_hz == [[1.7, 10.6], [1.6, 10.6]]


def test_the_shipped_calibration_is_of_the_shipped_plant_and_another_plant_is_warned_of():
    import warnings

    from rig.config import CalibrationWarning

    with warnings.catch_warnings():
        warnings.simplefilter("error", CalibrationWarning)  # the shipped points match the shipped plant
        config = load_config(CONFIGS / "mock.toml")
    assert config.controller.switching.source == "config" and config.controller.switching.amplitudes_m
    with pytest.warns(CalibrationWarning, match="calibrated on another plant"):
        load_config(CONFIGS / "mock.toml", ["plant.friction.coulomb_n=0"])

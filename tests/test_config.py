"""The experiment config: the shipped file validates, a bad value is refused by name, by
the package and by the workflow alike."""

import copy
import re
import subprocess
import sys

import pytest
import yaml

from mhd_repro import cli
from mhd_repro.config import (DEFAULT_CONFIG, REPO_ROOT, ConfigError, from_mapping, load_config,
                               override, section_overrides)


@pytest.fixture
def raw():
    return yaml.safe_load(DEFAULT_CONFIG.read_text())


def test_shipped_config_validates():
    config = load_config()
    assert config.channel.groups % (config.channel.sensors - 1) == 0
    assert config.groups_per_section * (config.channel.sensors - 1) == config.channel.groups
    assert config.sensor_positions[0] == 0.0
    assert config.sensor_positions[-1] == config.channel.length


@pytest.mark.parametrize("section, key, value", [
    ("channel", "length", -1.0),
    ("channel", "groups", 2.5),
    ("gas", "gamma", 1.0),
    ("limits", "choke_mach", 0.9),
    ("cost", "p1", "twenty"),
])
def test_bad_value_names_the_key(raw, section, key, value):
    bad = copy.deepcopy(raw)
    bad[section][key] = value
    with pytest.raises(ConfigError, match=f"'{section}.{key}'"):
        from_mapping(bad)


def test_an_unknown_improvement_rule_names_the_key(raw):
    bad = copy.deepcopy(raw)
    bad["online"]["improvement"]["rule"] = "newton"
    with pytest.raises(ConfigError, match="'online.improvement.rule'.*paper.*exploration_band"):
        from_mapping(bad)


@pytest.mark.parametrize("path", [
    "seed_offset",                          # top level
    "offline.fit_iteration",                # a misspelt key of a stage's section
    "online.cases.sequential.improvements",  # a key of another case
    "verification.report_point.altitude",
])
def test_unknown_key_is_refused_by_name(raw, path):
    bad = copy.deepcopy(raw)
    *parents, key = path.split(".")
    node = bad
    for name in parents:
        node = node[name]
    node[key] = 1
    where = ".".join(parents) or "<top level>"
    with pytest.raises(ConfigError, match=rf"'{where}'.*'{key}' was unexpected"):
        from_mapping(bad)


def test_missing_key_is_named(raw):
    bad = copy.deepcopy(raw)
    del bad["cost"]["p1"]
    with pytest.raises(ConfigError, match="cost.*'p1'"):
        from_mapping(bad)


def test_groups_must_divide_into_sections(raw):
    bad = copy.deepcopy(raw)
    bad["channel"]["groups"] = 99
    with pytest.raises(ConfigError, match="channel.groups"):
        from_mapping(bad)


def test_missing_config_file(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "nope.yaml")


def test_cli_reports_a_bad_config_in_one_line(raw, tmp_path, capsys):
    raw["channel"]["length"] = -1.0
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(raw))
    code = cli.main(["simulate", "--config", str(path), "--altitude", "30", "--mach", "8",
                     "--current", "11"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "channel.length" in err


def _dry_run(raw, tmp_path, target):
    """``snakemake -n TARGET`` on ``raw`` as the config file: (return code, its output)."""
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(raw))
    run = subprocess.run([sys.executable, "-m", "snakemake", "-n", "--nolock", target,
                          "--configfile", str(path)],
                         cwd=REPO_ROOT, capture_output=True, text=True, timeout=120)
    return run.returncode, run.stdout + run.stderr


def test_workflow_stops_on_a_bad_config_value(raw, tmp_path):
    raw["channel"]["length"] = -1.0
    code, log = _dry_run(raw, tmp_path, "all")
    assert code != 0
    assert "['channel']['length']" in log, log


def test_section_overrides_replace_exactly_the_given_keys(raw):
    changed = copy.deepcopy(raw)
    values = {"improvement": {"rule": "exploration_band"},
              "cases": {"bootstrapped": {"schedule": [[75, 75], [50], [30, 30], [25]]}}}
    for item in section_overrides("online", values):
        override(changed, item)
    expected = copy.deepcopy(raw)
    expected["online"]["improvement"]["rule"] = "exploration_band"
    expected["online"]["cases"]["bootstrapped"]["schedule"] = [[75, 75], [50], [30, 30], [25]]
    assert changed == expected
    assert from_mapping(changed).online.cases.bootstrapped.schedule[0] == (75, 75)


@pytest.mark.parametrize("new_step, message", [
    ({"improvement": {"rule": "paper"}}, r"\['new_step'\]\['improvement'\]\['rule'\]"),
    ({"improvement": {"rule": "exploration_band"},
      "cases": {"sequential": {"periods": 4}}}, "online.cases.sequential.periods"),
])
def test_workflow_stops_on_a_bad_new_step(raw, tmp_path, new_step, message):
    raw["new_step"] = new_step
    code, log = _dry_run(raw, tmp_path, "baselines")
    assert code != 0
    assert re.search(message, log), log

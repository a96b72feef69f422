"""The command line: reference passes, JSON shape, and one-line errors for bad input.

Reference values: the spec's solve_ivp table (spec/plant.md section 1, LSODA rtol 1e-10,
constant current in all 100 groups) and its sanity anchor (2.1 MW extracted for 0.165 MW
of beam power, 2.78 kg/s at 30 km, Mach 8, 11 A/m^2).
"""

import json
import subprocess
import sys

import numpy as np
import pytest

from mhd_repro import cli
from mhd_repro.config import load_config
from mhd_repro.physics.constants import AIR_MOLECULE_MASS, ELEMENTARY_CHARGE
from mhd_repro.physics.plant import Plant

KEYS = {"exit_mach", "cost", "choked", "x_choke", "sensor_mach", "section_utility"}


def simulate_json(capsys, *args):
    code = cli.main(["simulate", *args, "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert out.count("\n") == 1     # one JSON object, one line
    return json.loads(out)


@pytest.mark.parametrize("plant, exit_mach, cost", [
    ("nominal", 1.52128, -7.04148),
    ("actual", 1.84226, -4.05534),
])
def test_reference_pass(capsys, plant, exit_mach, cost):
    result = simulate_json(capsys, "--altitude", "30", "--mach", "8.0", "--current", "11",
                           "--plant", plant)
    assert KEYS <= result.keys()
    # test_plant.py's tolerance: half a unit of the printed digit plus 1e-6 (measured:
    # |dM| 4.9e-6 and 2.1e-6, |dJ| 3.7e-6 and 4.2e-6)
    assert result["exit_mach"] == pytest.approx(exit_mach, abs=6e-6)
    assert result["cost"] == pytest.approx(cost, abs=6e-6)
    assert result["choked"] is False and result["x_choke"] is None
    assert len(result["sensor_mach"]) == 5 and len(result["section_utility"]) == 4
    assert result["sensor_mach"][0] == pytest.approx(8.0)
    assert result["sensor_mach"][-1] == result["exit_mach"]
    # The section utilities and the exit terms add up to J (measured: exactly).
    assert sum(result["section_utility"]) == pytest.approx(result["cost"], rel=1e-12)


def test_choked_pass_has_nulls_downstream(capsys):
    # Spec reference: 30 km, M 8, 30 A/m^2 chokes at x = 2.2462 m with J = 3.52927.
    result = simulate_json(capsys, "--altitude", "30", "--mach", "8", "--current", "30")
    assert result["choked"] is True
    # as test_plant.py (measured: |dx_choke| 4.1e-5 m, |dJ| 8.5e-8)
    assert result["x_choke"] == pytest.approx(2.2462, abs=6e-5)
    assert result["cost"] == pytest.approx(3.52927, abs=6e-6)
    assert result["sensor_mach"][3:] == [None, None]     # sensors at 2.25 m and 3 m
    assert result["section_utility"][3] is None
    assert None not in result["section_utility"][:3]


def test_power_budget_matches_the_spec_anchor(capsys):
    result = simulate_json(capsys, "--altitude", "30", "--mach", "8", "--current", "11")
    # the anchor's rounding, half a unit of its last digit (measured: 2.7772 kg/s, 2.123 MW)
    assert result["mass_flow_kg_s"] == pytest.approx(2.78, abs=0.005)
    # Q_b = j_b eps_b / Z over the channel volume 0.0625 m^2 x 3 m, exactly.
    assert result["beam_power_w"] == pytest.approx(11 * 20e3 / 0.25 * 0.0625 * 3.0, rel=1e-12)
    assert result["electrical_power_w"] == pytest.approx(2.1e6, abs=0.05e6)


def test_energy_balance_agrees_with_the_extracted_power_integral(capsys):
    """P_el from the enthalpy balance equals the volume integral of k(1-k) sigma v^2 B^2."""
    config = load_config()
    result = simulate_json(capsys, "--altitude", "27", "--mach", "7.2", "--current", "20")
    plant = Plant(config)
    passes = plant.fly(27.0, 7.2, np.full((1, 100), 20.0), profiles=True)
    rho, v, _, n_e = passes.profiles[0].T
    ch, pl = config.channel, config.plasma
    sigma = ELEMENTARY_CHARGE * n_e * pl.mobility_density * AIR_MOLECULE_MASS / rho
    p_el = ch.load_factor * (1 - ch.load_factor) * sigma * v ** 2 * ch.magnetic_field ** 2
    # Simpson on the 3 cm group grid; the unresolved inlet transient costs 0.23 % (measured).
    h = passes.x[1] - passes.x[0]
    integral = h / 3 * (p_el[0] + 4 * p_el[1:-1:2].sum() + 2 * p_el[2:-1:2].sum() + p_el[-1])
    assert result["electrical_power_w"] == pytest.approx(integral * ch.area, rel=5e-3)


def test_no_beam_no_interaction(capsys):
    """Without ionization the seed n_e gives no MHD interaction: the flow passes unchanged."""
    result = simulate_json(capsys, "--altitude", "30", "--mach", "8", "--current", "0")
    # measured: exit Mach 7.2e-6 below 8, P_el 5.6 W (of 2.1 MW at 11 A/m^2)
    assert result["exit_mach"] == pytest.approx(8.0, rel=2e-5)
    assert result["beam_power_w"] == 0.0
    assert abs(result["electrical_power_w"]) < 15.0


def test_file_with_100_values(tmp_path, capsys):
    currents = np.linspace(5.0, 15.0, 100)
    csv = tmp_path / "currents.csv"
    csv.write_text(",".join(repr(float(c)) for c in currents))
    lines = tmp_path / "currents.txt"
    lines.write_text("# j_b, A/m^2\n" + "\n".join(repr(float(c)) for c in currents) + "\n")
    a = simulate_json(capsys, "--altitude", "30", "--mach", "8", "--current", str(csv))
    b = simulate_json(capsys, "--altitude", "30", "--mach", "8", "--current", str(lines))
    assert a == b
    expected = Plant(load_config()).fly(30.0, 8.0, currents[None])
    assert a["exit_mach"] == pytest.approx(expected.exit_mach[0], rel=1e-12)


def test_human_readable_output(capsys):
    assert cli.main(["simulate", "--altitude", "30", "--mach", "8", "--current", "11"]) == 0
    out = capsys.readouterr().out
    assert "exit Mach            1.52128" in out
    assert "MW" in out and "kg/s" in out


def _write(path, values, sep="\n"):
    path.write_text(sep.join(values))
    return str(path)


def assert_bad_input(code, out, err):
    """The README's promise for bad input: exit code 2 and one line
    ``mhd-repro: error: ...`` on stderr, nothing on stdout."""
    assert code == 2, f"exit code {code}, not 2: {err!r}"
    assert out == ""
    assert err.count("\n") == 1 and err.startswith("mhd-repro: error: "), err
    assert "Traceback" not in err


@pytest.mark.parametrize("altitude, mach, current", [
    ("-5", "8", "11"), ("81", "8", "11"), ("30", "1.01", "11"), ("30", "8", "500"),
    ("30", "8", "0")])
def test_the_edges_of_the_ranges_are_accepted(capsys, altitude, mach, current):
    """The README's ranges include their ends: -5 and 81 km, any Mach above 1, 0 and
    500 A/m^2 fly."""
    simulate_json(capsys, "--altitude", altitude, "--mach", mach, "--current", current)


@pytest.mark.parametrize("args, problem", [
    (["--altitude", "90", "--mach", "8", "--current", "11"], "altitude"),
    (["--altitude", "81.1", "--mach", "8", "--current", "11"], "altitude"),
    (["--altitude", "-6", "--mach", "8", "--current", "11"], "altitude"),
    (["--altitude", "30", "--mach", "1.0", "--current", "11"], "mach"),
    (["--altitude", "30", "--mach", "0.5", "--current", "11"], "mach"),
    (["--altitude", "30", "--mach", "8", "--current", "-1"], "current"),
    (["--altitude", "30", "--mach", "8", "--current", "nan"], "finite"),
    (["--altitude", "30", "--mach", "8", "--current", "lots"], "current"),
    (["--altitude", "30", "--mach", "8", "--current", "501"], "current"),
    (["--altitude", "30", "--mach", "8", "--current", "500.5"], "current"),
    (["--altitude", "thirty", "--mach", "8", "--current", "11"], "altitude"),
    (["--altitude", "30", "--mach", "8", "--current", "11", "--plant", "ideal"], "plant"),
    (["--mach", "8", "--current", "11"], "altitude"),
    (["--altitude", "30", "--mach", "8", "--current", "11", "--config", "nope.yaml"],
     "nope.yaml"),
])
def test_bad_input_is_one_line(capsys, args, problem):
    """A flight condition or current outside the models' range, a malformed option or a
    missing config file: exit code 2 and one line naming the problem."""
    code = cli.main(["simulate", *args])
    out, err = capsys.readouterr()
    assert_bad_input(code, out, err)
    assert problem in err.lower()


@pytest.mark.parametrize("values, sep", [
    (["11"] * 99, "\n"),
    (["11"] * 101, ","),
    (["11"] * 99 + ["eleven"], "\n"),
    (["11"] * 99 + ["-3"], ","),
    ([], "\n"),
])
def test_bad_current_file_is_one_line(tmp_path, capsys, values, sep):
    """A current file without exactly 100 valid values: exit code 2, one line naming it."""
    path = _write(tmp_path / "currents.csv", values, sep)
    code = cli.main(["simulate", "--altitude", "30", "--mach", "8", "--current", path])
    out, err = capsys.readouterr()
    assert_bad_input(code, out, err)
    assert "currents.csv" in err


def test_missing_current_file(capsys):
    """A --current that is neither a number nor a file: exit code 2, one line naming it."""
    code = cli.main(["simulate", "--altitude", "30", "--mach", "8",
                     "--current", "no/such/currents.csv"])
    out, err = capsys.readouterr()
    assert_bad_input(code, out, err)
    assert "no/such/currents.csv" in err


@pytest.mark.parametrize("key, value", [
    ("channel.length", -1.0),          # a negative length
    ("cost.p1", "twenty"),             # a string for a number
    ("limits.current_max", -5.0),      # a negative current limit
    ("channel.groups", 99),            # groups that do not divide into the 4 sections
])
def test_bad_config_value_is_one_line(tmp_path, capsys, key, value):
    """A config file with a bad value, given with --config: exit code 2 and one line
    naming the key, before anything is flown."""
    import yaml

    from mhd_repro.config import DEFAULT_CONFIG

    data = yaml.safe_load(DEFAULT_CONFIG.read_text())
    section, name = key.split(".")
    data[section][name] = value
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    code = cli.main(["simulate", "--config", str(path), "--altitude", "30", "--mach", "8",
                     "--current", "11"])
    out, err = capsys.readouterr()
    assert_bad_input(code, out, err)
    assert key in err


def test_help_lists_every_stage(capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    for command in cli.COMMANDS:
        assert command in out


def test_a_stage_not_written_yet_is_one_line(monkeypatch, capsys):
    monkeypatch.setitem(cli.COMMANDS, "future", ("mhd_repro.no_such_stage", "to come"))
    code = cli.main(["future"])
    out, err = capsys.readouterr()
    assert_bad_input(code, out, err)
    assert "not available" in err


def test_stage_errors_are_one_line(monkeypatch, capsys):
    """A stage's ValueError/OSError reaches the user as one line, not a traceback."""
    import mhd_repro.physics.simulate as simulate

    def fail(args):
        raise OSError("disk full\nsecond line")
    monkeypatch.setattr(simulate, "run", fail)
    code = cli.main(["simulate", "--altitude", "30", "--mach", "8", "--current", "11"])
    assert code == 2
    assert capsys.readouterr().err == "mhd-repro: error: disk full second line\n"


def test_installed_entry_points():
    """python -m mhd_repro in a fresh process: JSON on stdout; an error has no traceback."""
    ok = subprocess.run([sys.executable, "-m", "mhd_repro", "simulate", "--altitude", "30",
                         "--mach", "8", "--current", "11", "--json"],
                        capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout)["exit_mach"] == pytest.approx(1.52128, abs=6e-6)
    bad = subprocess.run([sys.executable, "-m", "mhd_repro", "simulate", "--altitude", "30",
                          "--mach", "0.9", "--current", "11"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2
    assert "Traceback" not in bad.stderr and bad.stderr.count("\n") == 1

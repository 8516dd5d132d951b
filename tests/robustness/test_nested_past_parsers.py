"""A crafted file nested deeper than its parser's recursion limit (JSON, YAML, TOML) is a
one-line error naming the file, as any file that does not parse is, never a traceback (review 5:
RecursionError escaped json, yaml and tomllib where their syntax errors were caught)."""

import pytest

from vtr_cli.errors import CalibrationError, MapFormatError, ScenarioError
from vtr_cli.logs.calib import load_calibration
from vtr_cli.sim.scenario import load_tuning, parse_scenario
from vtr_cli.store.table import read_table

DEEP = 100_000  # brackets: far past Python's recursion limit (1,000), in 100 kB of text


def one_line(err, path) -> None:
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_a_deep_scenario_or_params_file_is_not_valid_toml(tmp_path):
    f = tmp_path / "params.toml"
    f.write_text("a = " + "[" * DEEP)
    with pytest.raises(ScenarioError, match="not valid TOML") as e:
        load_tuning(f)
    one_line(e, f)
    with pytest.raises(ScenarioError, match="not valid TOML") as e:
        parse_scenario(f.read_text(), str(f))
    one_line(e, f)


def test_a_deep_calibration_file_is_not_valid_yaml(tmp_path):
    f = tmp_path / "left.yaml"
    f.write_text("[" * DEEP)
    with pytest.raises(CalibrationError, match="not valid YAML") as e:
        load_calibration([f, f])
    one_line(e, f)


def test_a_table_whose_header_line_is_deep_is_not_a_table(tmp_path):
    f = tmp_path / "steps.csv"
    # within the header line's length bound (64 Ki characters), still far past the recursion limit
    f.write_text("# " + "[" * 60_000 + "\na\n1\n")
    with pytest.raises(MapFormatError, match="no format header line") as e:
        read_table(f, "vtr-steps", 1, ("a",), MapFormatError)
    one_line(e, f)

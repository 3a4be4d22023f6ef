"""Parameter records: unknown keys and inadmissible values are refused, all at once."""

import pathlib

import pytest

from common.records import ConfigError
from fullmodel.case import Case
from thinlayer.params import ThinLayerParams


def test_unknown_and_out_of_range_keys_are_reported_together():
    with pytest.raises(ConfigError) as info:
        Case.from_dict({"physics": {"etaa": 1.0, "delta0": 3.0, "closure": "free"},
                        "mesh": {"nx": 0}})
    text = str(info.value)
    for fragment in ("etaa", "delta0", "closure", "mesh.nx"):
        assert fragment in text


def test_types_are_checked_and_round_trip_is_exact():
    with pytest.raises(ConfigError, match="expected a number"):
        ThinLayerParams.from_dict({"beta": "3.14"})
    with pytest.raises(ConfigError, match="expected an integer"):
        Case.from_dict({"mesh": {"nz": 2.5}})
    p = Case.from_dict({"physics": {"alpha_y": 0.04, "closure": "traction_free"}})
    assert Case.from_dict(p.to_dict()) == p
    assert p.flat()["physics.closure"] == "traction_free"
    assert "| `physics.eta` |" in Case.describe()


def test_nested_records_run_their_own_cross_field_checks():
    with pytest.raises(ConfigError, match="physics: delta0 must be < 2"):
        Case.from_dict({"physics": {"delta0": 2.0}})


def test_toml_files_are_read_and_checked(tmp_path):
    good = tmp_path / "good.toml"
    good.write_text("delta0 = 1.2\nJ0 = 2.0\n")
    assert ThinLayerParams.from_toml(good).J0 == 2.0
    bad = tmp_path / "bad.toml"
    bad.write_text("delta0 = [1\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        ThinLayerParams.from_toml(bad)


def test_a_renamed_key_is_read_with_a_deprecation_warning():
    from thinlayer.runcase import Output

    with pytest.warns(FutureWarning, match="output.dir is deprecated; write output.directory"):
        old = Output.from_dict({"dir": "runs/x"}, "output")
    assert old == Output.from_dict({"directory": "runs/x"}, "output")
    with pytest.raises(ConfigError, match="both given"):
        Output.from_dict({"dir": "a", "directory": "b"}, "output")


def test_fullmodel_cases_readme_holds_the_generated_table():
    """fullmodel/cases/README.md reproduces Case.describe(): a new or changed key shows."""
    readme = pathlib.Path(__file__).resolve().parents[1] / "fullmodel" / "cases" / "README.md"
    assert Case.describe().rstrip("\n") in readme.read_text()

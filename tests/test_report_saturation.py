"""The validation report's section 7 reads stored saturation studies and temporal
records: it recomputes their statistics from the stored fields and refuses a study or
record that does not follow from them, or that is not one at all (no solve: seconds)."""

import json
import shutil

import pytest

from comparison.report.compute import (
    STUDY_CONSISTENCY,
    saturation_study,
    study_folder,
    temporal_record,
)
from comparison.report.config import STORED_STUDIES, STORED_TEMPORAL


@pytest.fixture
def study(tmp_path):
    """A copy of the first stored study (the report point's pattern run)."""
    copy = tmp_path / "study"
    source = study_folder(STORED_STUDIES[0])
    copy.mkdir()
    for name in ("saturation.json", "pattern_full.h5"):
        shutil.copy(source / name, copy / name)
    return copy


def test_a_stored_study_follows_from_its_fields(study):
    st = saturation_study(study)
    assert st["consistency"]["compared"] > 30
    assert st["consistency"]["largest_relative_difference"] < STUDY_CONSISTENCY
    # the far field is the box's m = 3 mode: ky = 2π 3/Ly
    ky = st["summary"]["spectrum"]["dominant_ky"]
    assert ky == pytest.approx(2 * 3.141592653589793 * 3 / st["case"]["mesh"]["Ly"], rel=1e-9)
    assert st["secondary_flow"]["t"] and st["ended"]["floor_over_h0"] > 0


def test_a_study_whose_record_does_not_follow_from_its_fields_is_refused(study):
    path = study / "saturation.json"
    record = json.loads(path.read_text())
    record["results"]["full"]["downstream"]["far_rms_h_over_h0"] *= 1.01
    path.write_text(json.dumps(record))
    with pytest.raises(ValueError, match="does not follow from its pattern_full.h5") as err:
        saturation_study(study)
    assert "downstream.far_rms_h_over_h0" in str(err.value)


def test_what_is_not_a_study_is_refused(study):
    (study / "pattern_full.h5").unlink()
    with pytest.raises(ValueError, match="pattern_full.h5: missing"):
        saturation_study(study)
    (study / "saturation.json").write_text(json.dumps({"full": {}}))  # an analysis, not a study
    shutil.copy(study_folder(STORED_STUDIES[0]) / "pattern_full.h5", study)
    with pytest.raises(ValueError, match="not a saturation study's record"):
        saturation_study(study)


@pytest.fixture
def temporal_copy(tmp_path):
    """A copy of the first stored temporal record (four Gn on three meshes) and its fields."""
    source = study_folder(STORED_TEMPORAL[0])
    record = json.loads(source.read_text())
    shutil.copy(source, tmp_path / source.name)
    shutil.copy(source.parent / record["fields"], tmp_path / record["fields"])
    return tmp_path / source.name


def test_a_temporal_record_follows_from_its_fields(temporal_copy):
    rec = temporal_record(temporal_copy)
    assert rec["consistency"]["compared"] >= 72
    assert rec["consistency"]["largest_relative_difference"] < STUDY_CONSISTENCY
    for st in rec["studies"]:
        for run in st["runs"]:
            # the box's exact rate, recomputed (fullmodel.stability), is the record's
            assert run["exact_rate"] == pytest.approx(run["exact_rate_stored"], rel=1e-8)
            # the rate extrapolated to a → 0 meets it (3e-3 measured for Gn ≤ 0.6; 3 % at
            # Gn = 0.8 from a = 0.01, where c a² is not small)
            assert abs(run["lambda0_error"]) < (4e-3 if st["Gn"] <= 0.6 else 0.035)
            assert run["landau_c"] > 0  # subcritical at every Gn of the band
    # the times to 0.5 h0 on ny = 20 and 40 agree to 1 % (mesh-converged)
    for st in rec["studies"]:
        t20, t40 = (r["t_first_below"]["0.5"] for r in st["runs"] if r["ny"] in (20, 40))
        assert abs(t20 / t40 - 1) < 0.01


def test_a_temporal_record_that_does_not_follow_from_its_fields_is_refused(temporal_copy):
    record = json.loads(temporal_copy.read_text())
    record["studies"][1]["runs"][2]["history"]["t_first_below"]["0.2"] *= 1.01
    temporal_copy.write_text(json.dumps(record))
    with pytest.raises(ValueError, match="does not follow from its temporal_fields.h5") as err:
        temporal_record(temporal_copy)
    assert "gn0.35_ny40: t_first_below.0.2" in str(err.value)


def test_what_is_not_a_temporal_record_is_refused(temporal_copy):
    record = json.loads(temporal_copy.read_text())
    (temporal_copy.parent / record["fields"]).unlink()
    with pytest.raises(ValueError, match="temporal_fields.h5: missing"):
        temporal_record(temporal_copy)
    temporal_copy.write_text(json.dumps({"benchmark": "saturation_study"}))
    with pytest.raises(ValueError, match="not a temporal record with stored fields"):
        temporal_record(temporal_copy)

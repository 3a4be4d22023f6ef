"""The validation report's section 7 reads stored saturation studies: it recomputes their
statistics from the stored fields and refuses a study whose record does not follow from
them, or that is not a study at all (no solve: seconds)."""

import json
import shutil

import pytest

from comparison.report.compute import STUDY_CONSISTENCY, saturation_study, study_folder
from comparison.report.config import STORED_STUDIES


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

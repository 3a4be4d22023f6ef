"""The validation report end to end on its tiny preset, and the renderer's checks.

The numbers asserted are the report's own comparisons of the two models (coefficients
against the thin-layer integrals, fold fluxes, growth rates), at resolutions far below
the report's: tolerances are the discretization errors measured at these sizes.
"""

import json
import shutil

import pytest

from comparison.report.render import ReportInputError, load_inputs, render

pytestmark = pytest.mark.slow  # computes the tiny report


@pytest.fixture
def report_dir(tiny_report):
    """The tiny report (``tests/conftest.py``: computed once, shared with the notebook)."""
    return tiny_report


@pytest.mark.parallel
def test_report_compares_the_models(report_dir, comm):
    if comm.rank != 0:
        return
    import pathlib

    out = pathlib.Path(report_dir)
    numbers = json.loads((out / "report.json").read_text())
    for fig in numbers["figures"].values():
        assert (out / fig).stat().st_size > 10_000
    text = (out / "report.md").read_text()
    for heading in ("## 1.", "## 2.", "## 3.", "## 4.", "## 5.", "## 6.", "## 7."):
        assert heading in text
    # Section 7 reads the stored studies and draws each one's figures.
    studies = numbers["saturation"]["studies"]
    assert [st["folder"] for st in studies] == numbers["config"]["saturation"]["studies"]
    for st in studies:
        assert st["consistency"]["largest_relative_difference"] < 1e-3
        assert st["consistency"]["compared"] > 30
        names = numbers["saturation_figures"][st["label"]]
        assert len(names) >= 6
        for name in names:
            assert (out / name).stat().st_size > 10_000 and f"]({name})" in text

    # ... and the stored temporal records, with one figure each
    records = numbers["saturation"]["temporal"]
    assert [r["record"] for r in records] == numbers["config"]["saturation"]["temporal"]
    assert "### x-uniform stripes grown in time" in text
    for r in records:
        assert r["consistency"]["largest_relative_difference"] < 1e-3
        for name in numbers["saturation_figures"][f"temporal:{r['label']}"]:
            assert (out / name).stat().st_size > 10_000 and f"]({name})" in text

    co = numbers["sections"]["coefficients"]
    # μ of the exact ansatz on 2 layers: error 1.9e-4 relative (4.7e-5 absolute at nz = 4).
    assert abs(co["mu"]["value"] / co["mu"]["thin_layer"] - 1) < 3e-3
    assert abs(co["alpha2"]["value"] / co["alpha2"]["thin_layer"] - 1) < 0.02
    assert abs(co["alpha1"]["traction_free"]["value"]
               / co["alpha1"]["traction_free_derived"] - 1) < 0.03

    # The full model's fold: at δ = 1 the thin-layer fold flux within 1 %; at δ = 1.6 the
    # fold thickness agrees (0.01 %) while the flux differs by the ansatz error (~5 %).
    folds = {f["delta0"]: f for f in numbers["columns"]["folds"]}
    assert abs(folds[1.0]["J_fold_full"] / folds[1.0]["J_fold_reduced"] - 1) < 0.01
    assert abs(folds[1.6]["h_fold_full"] / folds[1.6]["h_fold_reduced"] - 1) < 1e-3

    # Transverse growth at ky h0 = 0.23: the long-wave regime, both closures.
    for closure in ("paper", "traction_free"):
        row = numbers["sections"]["growth"]["closures"][closure]["rows"][0]
        assert row["sign_kept"] and row["lambda_reduced"] > 0
        assert abs(row["lambda_full"] / row["lambda_reduced"] - 1) < 0.08  # 4.2 %, 3.5 %
        # The full model's exact linear theory: the 3D runs at this tiny resolution are
        # 7.3 % (paper) and 3.1 % (traction_free) above it (tests/test_fullmodel_stability
        # shows them converge); its band is reported.
        assert abs(row["lambda_full"] / row["lambda_exact"] - 1) < 0.1
        band = numbers["sections"]["growth"]["closures"][closure]["exact_band"]
        assert band["growth_max"] > row["lambda_exact"] and band["ky_band"] == "unbounded"

    # The reduced solver's forced chute grows at the reduced theory's spatial rate (two
    # independent code paths); the full model's κ needs a longer chute than this one
    # (benchmarks/results/fullmodel_growth_spatial.json).
    sp = numbers["spatial"]
    assert sp["kappa_reduced"] > 0
    assert 0 < sp["kappa_exact"] < sp["kappa_reduced"] and sp["absolute_growth_exact"] < 0
    assert abs(sp["reduced_solver"]["kappa"] / sp["kappa_reduced"] - 1) < 0.02
    assert sp["mass_error_max"] < 1e-9
    assert numbers["chute"]["thin"]["t"] == pytest.approx(12.0)
    assert numbers["chute"]["full"]["t"] == pytest.approx(12.0)


@pytest.mark.parallel
def test_render_refuses_inconsistent_inputs(report_dir, comm, tmp_path):
    if comm.rank != 0:
        return
    import h5py

    good = tmp_path / "good"
    shutil.copytree(report_dir, good)
    load_inputs(good)  # the original is consistent

    missing = tmp_path / "missing"
    shutil.copytree(good, missing)
    (missing / "data" / "growth.json").unlink()
    shutil.rmtree(missing / "thinlayer")
    (missing / "report.md").unlink()
    with pytest.raises(ReportInputError) as err:
        render(missing)
    assert "growth.json" in str(err.value) and "thinlayer" in str(err.value)
    assert not (missing / "report.md").exists()  # nothing drawn from a wrong folder

    other = tmp_path / "other"
    shutil.copytree(good, other)
    path = other / "data" / "spatial.json"
    d = json.loads(path.read_text())
    d["config"]["point"]["alpha_y"] = 0.25
    path.write_text(json.dumps(d))
    with open(other / "thinlayer" / "summary.json") as fh:
        s = json.load(fh)
    s["case"]["physics"]["J0"] = 0.3
    (other / "thinlayer" / "summary.json").write_text(json.dumps(s))
    with h5py.File(other / "fullmodel" / "series.h5", "a") as f:
        f.attrs["physics.beta"] = 0.0
    with pytest.raises(ReportInputError) as err:
        load_inputs(other)
    msg = str(err.value)
    assert "spatial.json" in msg and "point.alpha_y" in msg
    assert "J0" in msg and "physics.beta" in msg

    with pytest.raises(ReportInputError, match="config.json"):
        load_inputs(tmp_path / "nowhere")

    # A stored saturation study whose fields changed after the section was computed.
    stale = tmp_path / "stale"
    shutil.copytree(good, stale)
    path = stale / "data" / "saturation.json"
    d = json.loads(path.read_text())
    good_digest = d["result"]["studies"][0]["sha256"]["pattern_full.h5"]
    d["result"]["studies"][0]["sha256"]["pattern_full.h5"] = "0" * 64
    path.write_text(json.dumps(d))
    with pytest.raises(ReportInputError, match="changed since the saturation section"):
        load_inputs(stale)
    d["result"]["studies"][0]["sha256"]["pattern_full.h5"] = good_digest
    d["result"]["temporal"][0]["sha256"]["temporal_fields.h5"] = "0" * 64
    path.write_text(json.dumps(d))
    with pytest.raises(ReportInputError, match="temporal_fields.h5 changed since"):
        load_inputs(stale)


@pytest.mark.serial
@pytest.mark.parametrize("entry", ["comparison.report", "fullmodel.report"])
def test_bad_configuration_is_refused_before_anything_is_written(tmp_path, entry):
    """Also through the old entry point, which says it is deprecated and forwards."""
    import subprocess
    import sys

    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\n[point]\ndelta0 = 2.5\nJ00 = 1.0\n[chute]\nnx = 0\n')
    out = tmp_path / "out"
    # the old entry point with the old spelling of the folder (positional)
    where = ["--output", str(out)] if entry == "comparison.report" else [str(out)]
    res = subprocess.run([sys.executable, "-m", entry, "run", *where, "--config", str(bad)],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2
    for word in ("point.delta0", "J00", "chute.nx"):
        assert word in res.stderr
    assert ("deprecated" in res.stderr) == (entry == "fullmodel.report")
    assert not out.exists()

"""Benchmarks run in their short mode (seconds) and write JSON with their keys.  A
benchmark records numbers; nothing here asserts a timing."""

import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from fullmodel.output import read_series
from fullmodel.params import STEP_RTOL

pytestmark = pytest.mark.slow  # runs the benchmarks' short modes

ROOT = pathlib.Path(__file__).resolve().parents[1]


def run_short(script: str, out, *args, timeout=600) -> dict:
    """``benchmarks/SCRIPT --short --output OUT [args]``; its JSON."""
    res = subprocess.run([sys.executable, str(ROOT / "benchmarks" / script), "--short",
                          "--output", str(out), *args], cwd=ROOT, capture_output=True,
                         text=True, timeout=timeout)
    assert res.returncode == 0, res.stderr[-3000:]
    return json.loads(out.read_text())


def test_warm_start_guesses_short(tmp_path):
    """Per step, the guesses' residuals (relative to the last flow's) obey what their
    spans imply: the projection on one change is never worse than the linear
    extrapolation along it, and each further change can only lower the residual."""
    data = run_short("warm_start_guesses.py", tmp_path / "guesses.json")
    assert data["steps"] == 8 and len(data["per_step"]) == 6  # from the third solve on
    for key in ("all", "knot", "no_knot"):
        assert key in data["medians"]
    for row in data["per_step"]:
        assert row["projection2"] <= row["linear"] * (1 + 1e-10), row
        depths = [d for d in (2, 3, 4, 6, 8) if f"projection{d}" in row]
        for a, b in zip(depths[:-1], depths[1:], strict=True):
            assert row[f"projection{b}"] <= row[f"projection{a}"] * (1 + 1e-10), row
        parts = row["last_flow"]
        total = sum(v * v for v in parts.values())
        assert total == pytest.approx(1.0, rel=1e-10)  # the split covers every row once
        depths = [d for d in (2, 3, 4, 6, 8) if f"projection{d}_inlet" in row]
        for a, b in zip(depths[:-1], depths[1:], strict=True):
            assert row[f"projection{b}_inlet"] <= row[f"projection{a}_inlet"] * (1 + 1e-10)
    # With the inlet forcing split off, the extrapolation is the same where the noise is
    # linear over its three times (no knot since the solve before the last), and better
    # where a knot lies among them.
    tau = data["correlation_time"]
    rows = data["per_step"]
    spans = {"linear": [], "kinked": []}
    for before, row in zip(rows[:-1], rows[1:], strict=True):
        kinked = int(before["t_last"] // tau) != int(row["t"] // tau)
        spans["kinked" if kinked else "linear"].append(row)
        if kinked:
            assert row["linear_inlet"] < row["linear"], row
        else:
            assert row["linear_inlet"] == pytest.approx(row["linear"], rel=1e-6), row
    assert spans["kinked"], "the short run saw no knot of the inlet noise"


@pytest.mark.serial
def test_thinlayer_benchmark_short(tmp_path):
    data = run_short("thinlayer_chute.py", tmp_path / "thinlayer_chute.json", timeout=300)
    for key in ("benchmark", "case", "uniform_state", "full_run", "accuracy", "peak_rss_MB"):
        assert key in data
    fr = data["full_run"]
    for key in ("grid", "steps", "wall_s_total", "s_per_step", "s_per_step_explicit",
                "s_per_step_implicit_solves", "peak_rss_MB", "mass_defect_relative"):
        assert key in fr
    assert fr["steps"] == 100 and abs(fr["mass_defect_relative"]) < 1e-12
    acc = data["accuracy"]
    for key in ("window", "reference", "solver2d", "pypde", "comparison"):
        assert key in acc
    assert all(0 < m["error"] < 1 for m in acc["solver2d"])


@pytest.mark.serial
def test_fullmodel_stability_benchmark_short(tmp_path):
    data = run_short("fullmodel_stability.py", tmp_path / "fullmodel_stability.json")  # no NaN
    for key in ("timing", "points", "against_3d", "normal_gravity", "band_map", "wall_s"):
        assert key in data
    assert data["timing"]["lambda_ms"] > 0
    assert len(data["band_map"]["points"]) == 9
    assert data["against_3d"]["spatial"]["kappa_exact"] > 0


@pytest.mark.serial
def test_fullmodel_step_cost_benchmark_short(tmp_path):
    chute = run_short("fullmodel_step_cost.py", tmp_path / "step_cost.json",
                      "--configs", "baseline,new,new")["chutes"]["default"]
    # A configuration named twice runs twice (the machine's drift between the two).
    assert set(chute["simulated_time_speedup"]) == {"baseline", "new", "new (run 2)"}
    # 'new' stops each warm solve at a fraction of the step's change (STOKES_STEP_RTOL,
    # Newton's STEP_RTOL; the baseline at rtol), and both runs of it alike: they differ by
    # a small fraction of the tighter one (2.4e-8 h0 measured with 1e-4 for both).
    assert chute["state_difference"]["new (run 2)"]["max_dh_over_h0"] < 0.01 * STEP_RTOL
    for name, cfg in chute["configs"].items():
        for key in ("seconds_per_step", "seconds_per_simulated_time", "timers_per_step",
                    "stokes_iterations_mean", "spmv_equivalents_per_solve", "mean_dt",
                    "binding_limit", "newton_iterations_mean", "jacobians_per_step",
                    "peak_rss_MB_per_rank", "stokes_setup_share", "guess_residual_reduction",
                    "guess_seconds_per_solve", "spmv_equivalents_per_solve_interleaved"):
            assert key in cfg, (name, key)
        units = cfg["spmv_seconds_after_each_step"]
        assert len(units) == 4 and min(units) > 0  # one unit per step (--short: 4 steps)
    # ... and a configuration run twice is the same run (one rank: bit for bit).
    assert (chute["state_difference"]["new"]["max_dh_over_h0"]
            == chute["state_difference"]["new (run 2)"]["max_dh_over_h0"])
    assert chute["configs"]["new"]["solver"]["stokes"] == "factored"


@pytest.mark.serial
def test_saturation_study_short(short_saturation_study, tmp_path):
    """The pattern-chute pipeline of #12 on a tiny chute: both models run, every statistic
    and figure is written; then the analysis CLI on the same run, and its bad input.  (The
    run is ``tests/conftest.py``'s, shared with the saturation notebook.)"""
    out, res = short_saturation_study
    assert res.returncode == 0, res.stderr[-3000:]
    data = json.loads((out / "saturation.json").read_text())  # valid JSON: no NaN
    theory = data["linear_theory"]
    assert theory["ky_max"] > 0 and theory["kappa_at_ky_max"] > 0
    assert data["thin_run"]["completed"]
    for model in ("full", "thin"):
        r = data["results"][model]
        for key in ("downstream", "stripes", "crests", "autocorrelation", "spectrum",
                    "mass_and_mesh"):
            assert key in r, (model, key)
    full = data["results"]["full"]
    assert full["mass_and_mesh"]["max_mass_error"] < 1e-9
    assert full["secondary_flow"]["vy"] and "a_priori_fluxes" in full
    amplitude = full["a_priori_amplitude"]
    assert amplitude["snapshots"] >= 3 and amplitude["by_amplitude"]
    for name in ("full_h_maps.png", "thin_space_time.png", "amplitude_x.png",
                 "secondary_flow.png", "a_priori_fluxes.png", "a_priori_amplitude.png"):
        assert (out / name).stat().st_size > 0
    cli = [sys.executable, "-m", "comparison.saturation"]
    res = subprocess.run(cli + [str(out / "fullmodel"), "--output", str(tmp_path / "cli")],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    assert json.loads((tmp_path / "cli" / "saturation.json").read_text())["full"]["h0"] > 0
    res = subprocess.run(cli + [str(tmp_path / "nothing"), "--output", str(tmp_path / "bad")],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert not (tmp_path / "bad").exists()
    # The cost of the run's steps by window, from its own records (run_step_cost).
    costs = tmp_path / "costs.json"
    res = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "run_step_cost.py"),
                          str(out / "fullmodel"), "--windows", "1:3,4:6", "--output",
                          str(costs)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    windows = json.loads(costs.read_text())["windows"]
    series = read_series(out / "fullmodel")
    columns, steps = list(series["columns"]), series["steps"]
    first = steps[np.isin(steps[:, columns.index("step")], [1, 2, 3])]
    assert windows["1:3"]["count"] == 3
    assert windows["1:3"]["simulated_time"] == pytest.approx(
        first[:, columns.index("dt")].sum(), rel=1e-12)
    assert windows["1:3"]["seconds_per_step"] == pytest.approx(
        first[:, columns.index("wall")].mean(), rel=1e-12)
    res = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "run_step_cost.py"),
                          str(out / "fullmodel"), "--windows", "9:2"], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    # A quench set beside the run it restarted from (here: the run beside itself).
    quench = [sys.executable, str(ROOT / "benchmarks" / "saturation_quench.py"),
              "--reference", str(out / "fullmodel"), "--quench", str(out / "fullmodel")]
    res = subprocess.run(quench + ["--t-from", "0", "--output", str(tmp_path / "quench")],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    q = json.loads((tmp_path / "quench" / "quench.json").read_text())
    ref, same = q["reference"], q["quenches"][0]
    assert same["h_min_over_h0"] == ref["h_min_over_h0"] and same["Gn"] == ref["Gn"]
    h = read_series(out / "fullmodel")["h"]
    assert min(ref["h_min_over_h0"]) == pytest.approx(h.min() / ref["h0"], rel=1e-12)
    assert (tmp_path / "quench" / "quench.png").stat().st_size > 0
    res = subprocess.run(quench + ["--t-from", "1e9", "--output", str(tmp_path / "no")],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 2 and "Traceback" not in res.stderr


@pytest.mark.serial
def test_saturation_onset_short(tmp_path):
    """The onset-against-noise study's pipeline: runs, tables, fits, figure (not physics)."""
    out = tmp_path / "onset"
    res = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "saturation_onset.py"),
                          "--short", "--output", str(out), "--levels", "1e-4", "1e-3"],
                         cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    data = json.loads((out / "onset.json").read_text())  # valid JSON: no NaN
    for key in ("case", "eps", "levels", "t_from", "theory", "runs", "tables", "fits",
                "load_average_at_start", "wall_s", "figure"):
        assert key in data
    assert len(data["runs"]) == 2 and all(r["exit_code"] == 0 for r in data["runs"])
    assert data["theory"]["kappa"] is not None and data["theory"]["wave_speed"] > 0
    assert set(data["fits"]) == {"0.0001", "0.001"}  # two runs: too few to fit, reported
    assert all(f["slope"] is None for f in data["fits"].values())
    assert (out / "onset.png").stat().st_size > 10_000
    th = data["theory"]  # the noise-driven rate: κ(ω) weighted by the noise's spectrum
    assert th["frequency_response"]["kappa"][0] == pytest.approx(th["kappa"], rel=1e-12)
    assert 0 < th["noise_driven_rate"] < th["kappa"]
    assert all("profile_rate" in t for t in data["tables"])
    # the same runs analysed again without running them: the same tables
    again = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "saturation_onset.py"),
                            "--short", "--from-runs", "--output", str(out), "--levels",
                            "1e-4", "1e-3"], cwd=ROOT, capture_output=True, text=True,
                           timeout=600)
    assert again.returncode == 0, again.stderr[-3000:]
    redone = json.loads((out / "onset.json").read_text())
    assert redone["from_runs"] and redone["tables"] == data["tables"]
    bad = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "saturation_onset.py"),
                          "--short", "--output", str(tmp_path / "bad"), "--eps", "0.02", "0.7"],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "ε must be" in bad.stderr
    assert not (tmp_path / "bad").exists()


@pytest.mark.serial
def test_saturation_temporal_short(tmp_path):
    """The temporal study's pipeline: two meshes of the x-periodic layer, their analysis
    and the figure (not physics), the same analysis from the stored runs, and bad input."""
    out = tmp_path / "temporal"
    script = str(ROOT / "benchmarks" / "saturation_temporal.py")
    res = subprocess.run([sys.executable, script, "--short", "--output", str(out),
                          "--store-fields"], cwd=ROOT, capture_output=True, text=True,
                         timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    data = json.loads((out / "temporal.json").read_text())  # valid JSON: no NaN
    for key in ("case", "amplitudes", "floor_over_h0", "studies", "wall_s", "figure",
                "load_average_at_start"):
        assert key in data
    (study,) = data["studies"]
    th = study["theory"]
    assert th["Ly"] == pytest.approx(2 * np.pi / th["ky_max"])
    assert th["box_rate"] == pytest.approx(th["growth_max"], rel=1e-9)
    assert [r["ny"] for r in study["runs"]] == [6, 12]
    for run in study["runs"]:
        assert run["exact_rate"] == pytest.approx(th["box_rate"], rel=1e-9)
        assert run["history"]["fate"] == "growing"  # t_end = 60: still linear
        assert run["history"]["x_nonuniformity"] < 1e-10  # the "right" diagonals
        assert len(run["history"]["t"]) == len(run["mode_amplitude_over_h0"])
    assert study["across_meshes"]["fates"] == ["growing", "growing"]
    red = study["reduced_model"]  # the paper's model in the same box, its own linear rate
    assert red["fate"] == "growing" and abs(red["mass_defect"]) < 1e-10
    assert red["landau"]["lambda0"] == pytest.approx(red["exact_rate"], rel=1e-2)
    assert (out / "temporal.png").stat().st_size > 10_000
    import h5py

    with h5py.File(out / data["fields"]) as f:  # the runs' h(t, y) with their parameters
        assert sorted(f) == ["gn0.35_ny12", "gn0.35_ny6"]
        g = f["gn0.35_ny12"]
        assert g["h"].shape == (g["t"].size, 12) and g.attrs["mesh.ends"] == "periodic"
        h_first = g["h"][0] / g.attrs["h0"]
        assert np.ptp(h_first) == pytest.approx(0.02, rel=1e-5)  # 1 ± a cos, a = 0.01
    again = subprocess.run([sys.executable, script, "--short", "--from-runs", "--output",
                            str(out)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr[-3000:]
    redone = json.loads((out / "temporal.json").read_text())

    def analysis(record):  # the runs' wall times are those of the call that ran them
        return [[{k: v for k, v in r.items() if k != "wall_s"} for r in st["runs"]]
                for st in record["studies"]]

    assert redone["from_runs"] and analysis(redone) == analysis(data)
    bad = subprocess.run([sys.executable, script, "--output", str(tmp_path / "bad"),
                          "--ny", "7"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "ny must be even" in bad.stderr
    assert not (tmp_path / "bad").exists()
    chute = subprocess.run([sys.executable, script, "--short", "--output", str(tmp_path / "bad"),
                            str(ROOT / "fullmodel" / "cases" / "default.toml")], cwd=ROOT,
                           capture_output=True, text=True, timeout=120)
    assert chute.returncode == 2 and "mesh.ends = 'periodic'" in chute.stderr
    assert not (tmp_path / "bad").exists()


def test_solver_tolerance_short(tmp_path):
    """The tolerance study's pipeline on a tiny chute: the reference, the step tolerances
    and the half time step, their numbers and end-state differences; again from the
    stored runs; bad input (not the numbers: those are the research chute's)."""
    script = str(ROOT / "benchmarks" / "solver_tolerance.py")
    out = tmp_path / "tol"
    res = subprocess.run([sys.executable, script, "--short", "--output", str(out)],
                         cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    data = json.loads((out / "solver_tolerance.json").read_text())
    runs = {r["variant"]: r for r in data["runs"]}
    assert list(runs) == ["rtol1e-10", "step_rtol1e-4", "newton_step_rtol1e-4", "predictor",
                          "half_dt"]
    ref = runs["rtol1e-10"]
    assert ref["end_state_difference"]["h_over_h0"] == 0.0
    assert all(v == 0.0 for v in ref["numbers_relative_change"].values())
    assert runs["half_dt"]["steps"] > ref["steps"]  # half the step: more of them
    assert runs["half_dt"]["end_state_difference"]["h_over_h0"] > 0
    for r in runs.values():
        assert r["numbers"]["t"] == pytest.approx(6.0) and r["stokes_factorizations"] >= 1
        assert r["seconds"]["newton"] > 0 and r["stokes_iterations_per_step"] >= 1
        # the SpMV unit, measured after the run on its end state, and the solves in it
        assert 0 < r["spmv_unit_s"] < r["seconds"]["stokes_solve"] / r["steps"]
        assert r["stokes_solve_spmv_equivalents_per_step"] == pytest.approx(
            r["seconds"]["stokes_solve"] / r["steps"] / r["spmv_unit_s"])
    again = subprocess.run([sys.executable, script, "--short", "--from-runs", "--output",
                            str(out)], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr[-3000:]
    redone = json.loads((out / "solver_tolerance.json").read_text())
    assert [r["numbers"] for r in redone["runs"]] == [r["numbers"] for r in data["runs"]]
    assert [r["spmv_unit_s"] for r in redone["runs"]] == [r["spmv_unit_s"]
                                                           for r in data["runs"]]
    bad = subprocess.run([sys.executable, script, "--short", "--output", str(tmp_path / "bad"),
                          "--repeat", "0"], cwd=ROOT, capture_output=True, text=True,
                         timeout=120)
    assert bad.returncode == 2 and "--repeat" in bad.stderr
    assert not (tmp_path / "bad").exists()

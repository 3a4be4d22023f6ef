"""The Stokes solver benchmark runs in short mode and writes the JSON it documents."""

from __future__ import annotations

import json
import os
import pathlib
import statistics
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow  # runs the Stokes benchmark's short mode

ROOT = pathlib.Path(__file__).resolve().parents[1]

CASE_KEYS = {
    "nz", "cells", "ranks", "method", "dofs", "dofs_per_rank", "converged", "reason",
    "iterations", "true_relative_residual", "rtol", "time_mesh", "time_assemble", "time_setup",
    "time_solve", "time_total", "time_matvec", "solve_matvec_units", "dofs_per_second_solve",
    "dofs_per_second_setup_and_solve", "peak_rss_mb_per_rank", "kb_per_dof_total", "u_norm",
    "p_norm", "options", "time_ksp_solve_all", "time_matvec_around_solve",
    "solve_matvec_units_interleaved", "ksp_solve_matvec_units",
}


@pytest.mark.serial
def test_stokes_benchmark_short(tmp_path):
    out = tmp_path / "stokes.json"
    env = {k: v for k, v in os.environ.items() if not k.startswith(("OMPI_COMM_WORLD", "PMIX"))}
    subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "stokes_solver.py"), "--short",
         "--output", str(out)],
        check=True, cwd=ROOT, env=env, timeout=300, capture_output=True,
    )
    doc = json.loads(out.read_text())
    assert doc["schema"] == "stokes_solver/1" and doc["short"] is True and doc["ranks"] == 1
    cases = doc["cases"]
    assert {c["method"] for c in cases} == {"gmres", "gmres_nodal_amg", "gmres_diagonal",
                                            "gmres_dolfinx_assembly", "minres",
                                            "minres_nodal_amg", "mumps", "mumps_ldlt",
                                            "factored", "factored_dolfinx_assembly"}
    assert len({c["nz"] for c in cases}) == 2
    for case in cases:
        assert CASE_KEYS <= case.keys(), CASE_KEYS - case.keys()
        assert case["converged"] and case["true_relative_residual"] < 1e-7
        assert case["dofs"] == sum(case["dofs_per_rank"])
        assert case["time_solve"] > 0 and case["solve_matvec_units"] > 0
        # The Krylov solve is a part of the timed region, each repeat's own.
        assert len(case["time_ksp_solve_all"]) == len(case["time_solve_all"])
        for ksp, region in zip(case["time_ksp_solve_all"], case["time_solve_all"], strict=True):
            assert 0 < ksp < region
        assert 0 < case["ksp_solve_matvec_units"] < case["solve_matvec_units_interleaved"]
        if case["method"].startswith("factored"):  # factors of a 3 %-moved mesh: a few its
            assert 1 < case["iterations"] <= 10 and case["warm_iterations"] <= case["iterations"]
            assert case["warm_true_relative_residual"] < 1e-7
    # The block upper-triangular preconditioner needs fewer iterations than the
    # block-diagonal one (before the night of 2026-12-17) on every mesh.
    iterations = {(c["method"], c["nz"]): c["iterations"] for c in cases}
    for nz in {c["nz"] for c in cases}:
        assert iterations["gmres", nz] < iterations["gmres_diagonal", nz], iterations
    # All methods solve the same problem: the same solution norms.
    for nz in {c["nz"] for c in cases}:
        norms = [(c["u_norm"], c["p_norm"]) for c in cases if c["nz"] == nz]
        for u_norm, p_norm in norms[1:]:
            assert abs(u_norm - norms[0][0]) < 1e-6 * norms[0][0]
            assert abs(p_norm - norms[0][1]) < 1e-6 * norms[0][1]


@pytest.mark.serial  # launches mpirun -n 1 and -n 2 itself
def test_stokes_efficiency_short(tmp_path):
    """The interleaved 1/2-rank driver: one pair in short mode, each run's JSON kept, the
    efficiency recomputed from the runs' own solve times, the same iterations on both."""
    out = tmp_path / "eff.json"
    env = {k: v for k, v in os.environ.items() if not k.startswith(("OMPI_COMM_WORLD", "PMIX"))}
    env |= {"OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1",
            "OMPI_MCA_rmaps_base_oversubscribe": "1"}
    subprocess.run([sys.executable, str(ROOT / "benchmarks" / "stokes_efficiency.py"),
                    "--short", "--output", str(out)],
                   check=True, cwd=ROOT, env=env, timeout=300, capture_output=True)
    doc = json.loads(out.read_text())
    assert doc["schema"] == "stokes_efficiency/1" and doc["short"] and doc["order"] == [1, 2]
    runs = [json.loads((tmp_path / "eff_runs" / name).read_text()) for name in doc["runs"]]
    assert [r["ranks"] for r in runs] == [1, 2]
    (pair,) = doc["pairs"]
    (size,) = pair["sizes"].values()
    one, two = (r["cases"][0] for r in runs)
    assert size["efficiency_solve"] == one["time_solve"] / (2 * two["time_solve"])
    assert size["efficiency_ksp_solve"] == (min(one["time_ksp_solve_all"])
                                            / (2 * min(two["time_ksp_solve_all"])))
    assert size["efficiency_matvec"] == one["time_matvec"] / (2 * two["time_matvec"])
    assert size["iterations"] == [one["iterations"], two["iterations"]]
    assert abs(one["iterations"] - two["iterations"]) <= 2
    assert pair["bandwidth_ratio"] > 0
    bad = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "stokes_efficiency.py"),
                          "--pairs", "0", "--output", str(tmp_path / "bad.json")],
                         cwd=ROOT, env=env, timeout=60, capture_output=True, text=True)
    assert bad.returncode == 2 and "--pairs" in bad.stderr
    assert not (tmp_path / "bad.json").exists() and not (tmp_path / "bad_runs").exists()


@pytest.mark.serial  # launches mpirun -n 2 itself
def test_stokes_efficiency_same_process_short(tmp_path):
    """Both counts and both methods in one run: the 1-rank problem is the whole 2-rank one,
    both counts solve it in about the same iterations (hypre's coarsening depends on the
    ranks), the methods take turns in every round and share its products, and each
    efficiency is recomputed from its round's own times."""
    out = tmp_path / "same.json"
    env = {k: v for k, v in os.environ.items() if not k.startswith(("OMPI_COMM_WORLD", "PMIX"))}
    env |= {"OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1",
            "OMPI_MCA_rmaps_base_oversubscribe": "1"}
    script = str(ROOT / "benchmarks" / "stokes_efficiency_same_process.py")
    subprocess.run(["mpirun", "-n", "2", sys.executable, script, "--short", "--operator-assembly",
                    "dolfinx", "--output", str(out)],
                   check=True, cwd=ROOT, env=env, timeout=300, capture_output=True)
    doc = json.loads(out.read_text())
    assert doc["schema"] == "stokes_efficiency_same_process/1" and doc["short"]
    methods = ["gmres_columns_additive", "gmres"]
    assert [c["method"] for c in doc["cases"]] == methods
    columns, amg = doc["cases"]
    for one, other in zip(columns["rounds"], amg["rounds"], strict=True):
        assert one["product_s"] == other["product_s"]
        assert one["own_rows_product_s"] == other["own_rows_product_s"]
    assert [r["methods_order"] for r in columns["rounds"]] == [methods, methods[::-1]]
    assert amg["summary"]["ksp_solve_efficiency_over_first_method"]["median"] == \
        statistics.median(a["efficiency_ksp_solve"] / c["efficiency_ksp_solve"]
                          for a, c in zip(amg["rounds"], columns["rounds"], strict=True))
    for case in doc["cases"]:
        assert case["operator_assembly"] == "dolfinx"
        assert sum(case["rows_per_rank"]) == case["rows_one_rank"] == case["dofs"]
        assert case["operator_type"] == "nest"  # the ceiling's AIJ copy left it as it was
        assert len(case["rounds"]) == 2
        assert [r["order"] for r in case["rounds"]] == [[1, 2], [2, 1]]
        for r in case["rounds"]:
            assert abs(r["iterations"][0] - r["iterations"][1]) <= 2
            for key, times in (("efficiency_solve", "solve_s"),
                               ("efficiency_ksp_solve", "ksp_solve_s"),
                               ("efficiency_product", "product_s"),
                               ("efficiency_ceiling", "own_rows_product_s")):
                assert r[key] == r[times][0] / (2 * r[times][1])
            assert 0 < r["ksp_solve_s"][0] < r["solve_s"][0]
            assert 0 < r["ksp_solve_s"][1] < r["solve_s"][1]
        summary = case["summary"]["efficiency_solve"]
        values = [r["efficiency_solve"] for r in case["rounds"]]
        assert summary["min"] == min(values) and summary["max"] == max(values)
    bad = subprocess.run([sys.executable, script, "--short", "--output", str(tmp_path / "b.json")],
                         cwd=ROOT, env=env, timeout=120, capture_output=True, text=True)
    assert bad.returncode == 2 and "exactly 2 ranks" in bad.stderr
    twice = subprocess.run(["mpirun", "-n", "2", sys.executable, script, "--methods", "gmres",
                            "gmres", "--output", str(tmp_path / "b.json")],
                           cwd=ROOT, env=env, timeout=120, capture_output=True, text=True)
    assert twice.returncode != 0 and "names a method twice" in twice.stderr
    assert not (tmp_path / "b.json").exists()

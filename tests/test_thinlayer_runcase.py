"""Case files: a tiny run end to end, the shipped cases, and refusals with nothing written."""

import json
import pathlib
import subprocess
import sys

import h5py
import numpy as np
import pytest

from common.records import ConfigError
from thinlayer import runcase

pytestmark = pytest.mark.serial

CASES = pathlib.Path(runcase.__file__).parent / "cases"
ROOT = pathlib.Path(__file__).resolve().parents[1]

TINY = """
[physics]
J0 = 0.2
[domain]
Lx = 40.0
Ly = 10.0
nx = 40
ny = 8
[inlet]
eps = 0.01
seed = 4
[time]
t_end = 20.0
dt = 0.5
output_interval = 5.0
[output]
directory = "{out}"
"""


def _write(tmp_path, text, name="case.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_tiny_case_end_to_end(tmp_path, capsys):
    out = tmp_path / "run"
    case = _write(tmp_path, TINY.format(out=out))
    assert runcase.main([str(case)]) == 0
    printed = json.loads(capsys.readouterr().out)
    summary = json.loads((out / "summary.json").read_text())
    assert printed == summary
    assert summary["completed"] and summary["t_reached"] == pytest.approx(20.0)
    assert abs(summary["mass"]["defect_vs_boundary_fluxes"]) < 1e-10 * summary["mass"]["initial"]
    for f in ("fields.h5", "snapshot_h.png", "profiles_far_end.png", "amplitude_x.png"):
        assert (out / f).stat().st_size > 0
    with h5py.File(out / "fields.h5") as f:
        assert f["h"].shape == (5, 40, 8) and f["A"].shape == (5, 40, 8)
        np.testing.assert_allclose(f["t"][:], [0, 5, 10, 15, 20])
        assert f.attrs["case.physics.J0"] == 0.2
        assert f.attrs["case.domain.nx"] == 40
        assert f.attrs["case.inlet.seed"] == 4
        # h0 carries J0 = μ h0³ A0 (the inlet's uniform state).
        h0, A0, mu = f.attrs["state.h0"], f.attrs["state.A0"], f.attrs["coefficients.mu"]
        assert mu * h0**3 * A0 == pytest.approx(0.2, rel=1e-12)
        # The stored snapshots are the solver's fields (float32).
        np.testing.assert_allclose(f["h"][-1], f["final/h"][:], rtol=1e-6)


@pytest.mark.slow
def test_run_is_reproducible_from_the_seed(tmp_path, capsys):
    h = []
    for k in range(2):
        out = tmp_path / f"run{k}"
        case = _write(tmp_path, TINY.format(out=out), name=f"c{k}.toml")
        assert runcase.main([str(case)]) == 0
        with h5py.File(out / "fields.h5") as f:
            h.append(f["final/h"][:])
    np.testing.assert_array_equal(h[0], h[1])


@pytest.mark.parametrize("edit, words", [
    (("[physics]\nJ0 = 0.2", "[physics]\nJ0 = 0.2\ndelt0 = 1.2"), ["delt0", "unknown"]),
    (("[inlet]", "[inlet]\nnoise = 1"), ["noise", "unknown"]),
    (("[extra]", None), ["extra"]),
    (("nx = 40", "nx = 1"), ["domain.nx", "below"]),
    (("eps = 0.01", "eps = -0.1"), ["inlet.eps"]),
    (("dt = 0.5", "dt = 0.3"), ["multiple"]),
    (("J0 = 0.2", "J0 = 0.01"), ["stable uniform state"]),
    (("nx = 40", "nx = 40.5"), ["integer"]),
])
def test_bad_cases_are_rejected_with_nothing_written(tmp_path, capsys, edit, words):
    out = tmp_path / "run"
    text = TINY.format(out=out)
    old, new = edit
    text = text + "\n[extra]\nx = 1\n" if new is None else text.replace(old, new)
    case = _write(tmp_path, text)
    assert runcase.main([str(case)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") >= 1 and err.startswith("error:")
    for w in words:
        assert w in err
    assert not out.exists()
    with pytest.raises(ConfigError):
        runcase.load_case(case)


@pytest.mark.slow
def test_shipped_cases_are_valid_and_shorten():
    names = sorted(p.name for p in CASES.glob("*.toml"))
    assert {"default.toml", "paper_fig3.toml", "stripes.toml"} <= set(names)
    for name in names:
        case = runcase.load_case(CASES / name)
        short = case.shortened()
        assert short.domain.nx <= 200 and short.domain.ny <= 32
        assert short.time.t_end <= 100 * short.time.dt
        assert short.domain.Lx / short.domain.nx == pytest.approx(case.domain.Lx / case.domain.nx)
    paper = runcase.load_case(CASES / "paper_fig3.toml")
    assert (paper.physics.delta0, paper.physics.flux_coeff, paper.physics.beta,
            paper.physics.J0, paper.physics.alpha_y) == (1.5, 0.025, 3.14, 1.75, 0.04)
    assert (paper.domain.Lx, paper.domain.Ly) == (2000.0, 200.0)


def test_cases_readme_is_generated_from_the_records():
    readme = (CASES / "README.md").read_text()
    assert runcase.describe_case() in readme


@pytest.mark.slow
def test_cli_dispatch_short(tmp_path):
    """``python -m thinlayer run`` and ``python -m thinlayer.runcase`` both run a case."""
    for module in (["-m", "thinlayer", "run"], ["-m", "thinlayer.runcase"]):
        out = tmp_path / module[-1]
        res = subprocess.run([sys.executable, *module, str(CASES / "default.toml"),
                              "--output", str(out), "--short"], cwd=ROOT, capture_output=True,
                             text=True, timeout=120)
        assert res.returncode == 0, res.stderr
        summary = json.loads(res.stdout)
        assert summary["case"]["domain"]["nx"] <= 200
        assert (out / "fields.h5").exists()

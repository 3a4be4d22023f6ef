"""``python -m thinlayer``: JSON output equal to the library's numbers; bad input refused."""

import json
import subprocess
import sys
import types

import pytest

from common.ansatz import closed_forms
from thinlayer import cli, stability, steady
from thinlayer.params import ThinLayerParams

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


def _run(*args):
    proc = subprocess.run([sys.executable, "-m", "thinlayer", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    return proc.returncode, proc.stdout, proc.stderr


@pytest.mark.slow  # the spatial rates: about 17 s of CPU each
def test_stability_json():
    args = {"--delta": "1.5", "--flux-coeff": "0.025", "--J0": "0.2", "--alpha-y": "0.04",
            "--eta": "1", "--beta": "3.14"}
    rc, out, err = _run("stability", *[x for kv in args.items() for x in kv])
    assert rc == 0, err
    data = json.loads(out)
    p = ThinLayerParams(delta0=1.5, flux_coeff=0.025, J0=0.2, alpha_y=0.04, eta=1.0, beta=3.14)
    assert data["parameters"] == p.to_dict()
    s = steady.stable_uniform_state(p)
    lw = stability.longwave(p, s.h0, s.A0)
    assert data["h0"] == pytest.approx(s.h0, rel=1e-12)
    assert data["A0"] == pytest.approx(s.A0, rel=1e-12)
    assert data["B"] == pytest.approx(lw["B"], rel=1e-12)
    assert data["advection_speed"] == pytest.approx(lw["advection_speed"], rel=1e-12)
    assert data["growth_max"] == pytest.approx(stability.growth_max(p, s), rel=1e-12)
    assert data["ky_max"] == pytest.approx(stability.ky_max(p, s), rel=1e-9)
    assert data["ky_band"] == pytest.approx(stability.ky_band(p, s), rel=1e-12)
    k0s = [k for k, _ in data["spatial_growth"]]
    assert len(k0s) == 10
    assert [g for _, g in data["spatial_growth"]] == pytest.approx(
        list(stability.spatial_growth(p, s, k0s)), rel=1e-9, abs=1e-14)
    assert data["convective"] is True and data["absolute_growth"] < 0
    assert data["regime"] == "convectively unstable"
    k_best, g_best = data["spatial_growth_max"]
    assert g_best >= max(g for _, g in data["spatial_growth"])
    assert g_best == pytest.approx(stability.spatial_growth(p, s, [k_best])[0], rel=1e-12)


@pytest.mark.slow  # the spatial rates: about 17 s of CPU each
def test_stability_outside_band_and_explicit_k0():
    rc, out, err = _run("stability", "--k0", "0.1", "0.5")
    assert rc == 0, err
    data = json.loads(out)
    assert data["ky_band"] is None and data["B"] < 0 and data["regime"] == "stable"
    assert [k for k, _ in data["spatial_growth"]] == [0.1, 0.5]
    assert all(g < 0 for _, g in data["spatial_growth"])


def test_coefficients_and_steady_json():
    rc, out, err = _run("coefficients")
    assert rc == 0, err
    data = json.loads(out)["integrals"]
    for key, value in closed_forms().to_dict().items():
        assert data[key]["closed_form"] == pytest.approx(value, rel=1e-15)
        assert data[key]["abs_diff"] < 1e-13
    rc, out, err = _run("steady", "--delta", "0.9", "--J0", "2")
    assert rc == 0, err
    data = json.loads(out)
    ref = steady.uniform_states(ThinLayerParams(delta0=0.9, J0=2.0))
    assert [s["h0"] for s in data["states"]] == pytest.approx([s.h0 for s in ref], rel=1e-12)
    assert [s["branch"] for s in data["states"]] == ["upper", "lower"]
    assert data["fold"]["J0"] == pytest.approx(steady.fold(0.9, 0.025).J0, rel=1e-12)


def test_phase_writes_json_and_png(tmp_path):
    out = tmp_path / "phase"
    rc, stdout, err = _run("phase", "--output", str(out), "--n-delta", "4", "--n-J", "3")
    assert rc == 0, err
    data = json.loads((out / "phase.json").read_text())
    assert (out / "phase.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(data["lines"]) == 4 and len(data["grid"]["J0"]) == 3
    assert json.loads(stdout)["files"]["png"] == str(out / "phase.png")
    for line in data["lines"]:
        assert line["J_fold"] < line["J_B"]


@pytest.mark.parametrize("args", [
    ["stability", "--J0", "-1"],
    ["stability", "--delta", "2.5"],
    ["stability", "--J0", "0.01"],          # below the fold: no stable uniform state
    ["stability", "--eta", "nan"],
    ["stability", "--k0", "-0.1"],
    ["stability", "--bogus", "1"],
    ["steady", "--flux-coeff", "abc"],
    ["nosuchcommand"],
    [],
])
def test_bad_input_is_refused(args):
    rc, out, err = _run(*args)
    assert rc == 2
    assert out == ""
    assert len(err.strip().splitlines()) == 1 and err.startswith("error:")


def test_old_spelling_of_the_output_option_is_accepted_and_deprecated(tmp_path):
    out = tmp_path / "phase"
    rc, stdout, err = _run("phase", "--out", str(out), "--n-delta", "2", "--n-J", "2")
    assert rc == 0, err
    assert "--out is deprecated; use --output" in err
    assert json.loads(stdout)["files"]["png"] == str(out / "phase.png")


def test_bad_phase_input_writes_nothing(tmp_path):
    out = tmp_path / "never"
    rc, stdout, err = _run("phase", "--output", str(out), "--delta", "3")
    assert rc == 2 and stdout == "" and not out.exists()
    rc, stdout, err = _run("phase", "--output", str(out), "--n-J", "1")
    assert rc == 2 and not out.exists()
    afile = tmp_path / "a_file"
    afile.write_text("x")
    rc, stdout, err = _run("phase", "--output", str(afile), "--n-delta", "2", "--n-J", "2")
    assert rc == 2 and afile.read_text() == "x" and err.startswith("error:")


def test_run_dispatches_to_runcase(monkeypatch):
    seen = {}
    fake = types.ModuleType("thinlayer.runcase")
    fake.main = lambda argv: seen.setdefault("argv", argv) and 0
    monkeypatch.setitem(sys.modules, "thinlayer.runcase", fake)
    import thinlayer

    monkeypatch.setattr(thinlayer, "runcase", fake, raising=False)
    assert cli.main(["run", "case.toml", "--steps", "3"]) == 0
    assert seen["argv"] == ["case.toml", "--steps", "3"]

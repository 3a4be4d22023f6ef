"""Every notebook (jupytext percent-format ``notebooks/*.py``) runs as a script in short
mode (CHUTEFLOW_SHORT=1, MPLBACKEND=Agg) and exits 0."""

import os
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.py"))


@pytest.mark.serial
@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs_in_short_mode(notebook, tmp_path):
    env = {**os.environ, "CHUTEFLOW_SHORT": "1", "MPLBACKEND": "Agg",
           "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    res = subprocess.run([sys.executable, str(notebook)], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, (f"{notebook.name} failed:\n{res.stdout[-3000:]}\n"
                                 f"{res.stderr[-3000:]}")

"""The code passes ruff (configuration in pyproject.toml)."""

import pathlib
import shutil
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_ruff_finds_nothing():
    ruff = shutil.which("ruff", path=str(pathlib.Path(sys.executable).parent))
    assert ruff, "ruff is installed by .ci/install (the 'lint' extra)"
    out = subprocess.run([ruff, "check", "--no-cache", "common", "comparison", "fullmodel",
                          "geometry", "thinlayer", "tests", "benchmarks", "notebooks", ".ci"],
                         cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr

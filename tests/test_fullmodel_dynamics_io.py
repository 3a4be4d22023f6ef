"""Case files, the `run` command, output files, checkpoint and restart of the full model."""

import json
import pathlib

import h5py
import numpy as np
import pytest
from mpi4py import MPI

from common.records import ConfigError
from fullmodel.case import Case, load_case
from fullmodel.cli import main
from fullmodel.params import SOLVE_TO_RTOL
from fullmodel.simulation import Simulation, SimulationError

pytestmark = pytest.mark.slow  # 3D runs with output, checkpoint and restart

TINY = """
[mesh]
Lx = 12.0
Ly = 6.0
nx = 3
ny = 2
nz = 3
[inlet]
J0 = 2.0
eps = 0.05
seed = 2
[time]
t_end = {t_end}
dt_initial = 0.2
[solver]
stokes = "direct"
[output]
directory = "{directory}"
series_interval = 0.0
xdmf_interval = 1.0
checkpoint_interval = 3
"""


def test_default_case_is_valid():
    case = load_case(pathlib.Path(__file__).parents[1] / "fullmodel/cases/default.toml")
    assert case.mesh.ends == "inflow" and case.physics.closure == "paper"
    from fullmodel.case import load_sweep

    runs = load_sweep(pathlib.Path(__file__).parents[1] / "fullmodel/cases/sweep_noise.toml")
    assert len(runs) == 6 and runs[5][1].output.directory.endswith("run_005")


def test_case_rejects_unknown_keys_and_bad_values_in_one_message(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[mesh]\nnx = 0\nwidth = 3.0\n[time]\ncfl = -1.0\n[physics]\nclosure = "x"\n')
    with pytest.raises(ConfigError) as info:
        load_case(bad)
    text = str(info.value)
    for piece in ("mesh.nx", "width", "time.cfl", "physics.closure"):
        assert piece in text
    out = tmp_path / "never"
    bad.write_text(bad.read_text() + f'[output]\ndirectory = "{out}"\n')
    assert main(["run", str(bad)]) == 2
    assert not out.exists()
    with pytest.raises(ConfigError, match="dt_min"):
        Case.from_dict({"time": {"dt_initial": 5.0, "dt_max": 1.0}})


@pytest.mark.parallel
def test_run_command_writes_readable_files(shared_tmp, comm, capsys):
    out = shared_tmp / "run"
    case_file = shared_tmp / "tiny.toml"
    if comm.rank == 0:
        case_file.write_text(TINY.format(t_end=2.0, directory=out))
    comm.Barrier()
    assert main(["run", str(case_file)]) == 0
    if comm.rank == 0:
        summary = json.loads(capsys.readouterr().out)
        assert summary["steps"] >= 5 and summary["mass_error_max"] < 1e-12
    comm.Barrier()
    with h5py.File(out / "series.h5", "r") as f:
        assert f.attrs["physics.delta0"] == 1.5 and f.attrs["inlet.J0"] == 2.0
        t = f["fields/time"][:]
        assert t[0] == 0.0 and abs(t[-1] - 2.0) < 1e-12 and np.all(np.diff(t) > 0)
        assert f["fields/h"].shape == (len(t), 3, 4)
        steps = f["steps"][:]
        cols = f["steps"].attrs["columns"].split(",")
        assert steps.shape[0] == summary_steps(out) and np.all(
            steps[:, cols.index("mass_error")] < 1e-12)
        # The inlet columns are held at h0; A measured from ρ is the column's there.
        assert np.allclose(f["fields/h"][-1][:, 0], f.attrs["h0"], rtol=1e-14)
        assert np.allclose(f["fields/A"][0], f.attrs["column_A"], rtol=5e-3)
    from dolfinx.io import XDMFFile

    snapshots = sorted(out.glob("fields_*.xdmf"))
    assert len(snapshots) >= 3  # t = 0, 1, 2
    with XDMFFile(MPI.COMM_WORLD, str(snapshots[-1]), "r") as xdmf:
        msh = xdmf.read_mesh(name="mesh")
    assert msh.topology.index_map(3).size_global == 6 * 3 * 2 * 3
    assert not list((out / ".tmp").glob("*"))
    # A second run into the same folder is refused before anything is touched.
    assert main(["run", str(case_file)]) == 2


def summary_steps(out):
    with h5py.File(out / "checkpoint.h5", "r") as f:
        return int(f.attrs["step"])


@pytest.mark.parallel
@pytest.mark.parametrize("sides", ["walls", "periodic"])
def test_restart_continues_as_the_uninterrupted_run(shared_tmp, comm, sides):
    """A checkpoint written on all ranks, continued on one rank (and on all ranks), gives
    the fields of the uninterrupted run to 1e-10."""
    case = Case.from_dict({"mesh": {"Lx": 12.0, "Ly": 6.0, "nx": 3, "ny": 2, "nz": 3,
                                    "sides": sides},
                           "inlet": {"J0": 2.0, "eps": 0.05, "seed": 5},
                           "initial": {"amplitude": 0.05, "mode_y": 2},
                           "time": {"t_end": 3.0, "dt_initial": 0.2},
                           # every solve to its rtol: the restarted chord Newton starts on a
                           # fresh Jacobian, and with the step tolerance stops elsewhere
                           "solver": {"stokes": "direct"} | SOLVE_TO_RTOL})
    ref = Simulation(case, comm=comm)
    for _ in range(4):
        ref.advance()
    checkpoint = shared_tmp / f"checkpoint_{sides}.h5"
    ref.write_checkpoint(checkpoint)
    ref.run()
    keys_ref, rho_ref = ref.rho_by_key()
    for other in (MPI.COMM_SELF, comm):
        again = Simulation(case, comm=other)
        again.read_checkpoint(checkpoint)
        assert again.step_count == 4
        again.run()
        assert again.step_count == ref.step_count
        assert np.max(np.abs(again.surface.h - ref.surface.h)) < 1e-10
        keys, rho = again.rho_by_key()
        assert np.array_equal(keys, keys_ref)
        assert np.max(np.abs(rho - rho_ref)) < 1e-10


def test_a_run_that_cannot_continue_stops_with_one_error_and_keeps_its_checkpoint(tmp_path):
    from fullmodel.output import RunOutput

    case = Case.from_dict({"mesh": {"Lx": 12.0, "Ly": 6.0, "nx": 3, "ny": 2, "nz": 3},
                           "inlet": {"J0": 2.0, "eps": 0.3, "seed": 2},
                           "time": {"t_end": 20.0, "dt_initial": 0.2, "dt_min": 1e-3,
                                    "h_max_factor": 1.002, "max_retries": 6},
                           "solver": {"stokes": "direct"},
                           "output": {"directory": str(tmp_path / "out"),
                                      "checkpoint_interval": 1}})
    sim = Simulation(case, comm=MPI.COMM_SELF, observers=[RunOutput(tmp_path / "out")])
    with pytest.raises(SimulationError, match="cannot continue") as info:
        sim.run()
    assert "checkpoint.h5" in str(info.value)
    with h5py.File(tmp_path / "out/checkpoint.h5", "r") as f:
        h = f["h"][:]
        assert f.attrs["step"] == sim.step_count
    # The kept state is admissible: every accepted step stayed within the bounds.
    assert h.max() <= 1.002 * sim.h0 and np.array_equal(h, sim.surface.h)
    with h5py.File(tmp_path / "out/series.h5", "r") as f:
        assert f["steps"].shape[0] == sim.step_count


def test_sweep_runs_each_case_into_its_own_folder_with_a_summary_table(tmp_path, capsys):
    import csv

    sweep = tmp_path / "sweep.toml"
    text = TINY.format(t_end=0.6, directory=tmp_path / "sweep")
    sweep.write_text(text + '\n[sweep]\n"inlet.eps" = [0.0, 0.1]\n"physics.closure" = '
                     '["paper", "traction_free"]\n')
    assert main(["run", str(sweep), "--index", "3"]) == 0
    assert not (tmp_path / "sweep/run_000").exists()
    assert main(["run", str(sweep), "--index", "0"]) == 0
    with open(tmp_path / "sweep/summary.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["index"]) for r in rows] == [0, 3]
    assert rows[1]["inlet.eps"] == "0.1" and rows[1]["physics.closure"] == "traction_free"
    assert all(r["status"] == "done" for r in rows)
    with h5py.File(tmp_path / "sweep/run_003/series.h5", "r") as f:
        assert f.attrs["inlet.eps"] == 0.1 and f.attrs["physics.closure"] == "traction_free"
    # A bad value anywhere in the sweep: one message, nothing run or written.
    bad = tmp_path / "bad_sweep.toml"
    bad.write_text(TINY.format(t_end=0.6, directory=tmp_path / "bad")
                   + '\n[sweep]\n"inlet.eps" = [0.0, 9.0]\n')
    assert main(["run", str(bad)]) == 2
    assert "sweep case 1" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()


def test_restart_replaces_the_snapshots_written_after_the_checkpoint(tmp_path):
    """A run restarted from an earlier checkpoint (as after a crash) keeps the XDMF
    snapshots up to the checkpoint and rewrites the later ones: one snapshot per time."""
    import re
    import shutil

    from fullmodel.runner import run_case

    out = tmp_path / "out"
    case = Case.from_dict({"mesh": {"Lx": 12.0, "Ly": 6.0, "nx": 3, "ny": 2, "nz": 2},
                           "inlet": {"J0": 2.0, "eps": 0.05, "seed": 5},
                           "time": {"t_end": 1.0, "dt_initial": 0.25, "dt_max": 0.25},
                           "solver": {"stokes": "direct"},
                           "output": {"directory": str(out), "xdmf_interval": 0.5}})
    assert run_case(case, comm=MPI.COMM_SELF)[0] == 0
    shutil.copy(out / "checkpoint.h5", tmp_path / "checkpoint_t1.h5")
    longer = case.replace(time=case.time.replace(t_end=2.0))
    assert run_case(longer, restart=True, comm=MPI.COMM_SELF)[0] == 0

    def times():
        return [float(re.search(r'<Time Value="([^"]+)"', p.read_text()).group(1))
                for p in sorted(out.glob("fields_*.xdmf"))]

    assert times() == pytest.approx([0.0, 0.5, 1.0, 1.5, 2.0])
    shutil.copy(tmp_path / "checkpoint_t1.h5", out / "checkpoint.h5")  # back to t = 1
    assert run_case(longer, restart=True, comm=MPI.COMM_SELF)[0] == 0
    assert times() == pytest.approx([0.0, 0.5, 1.0, 1.5, 2.0])
    assert len(list(out.glob("fields_*.h5"))) == 5

"""Batch runs that survive their scheduler (issue #14): SIGKILL at chosen moments and a
restart, SIGUSR1/SIGTERM/--wall-time stops with exit code 75, stale JIT cache entries,
physically impossible cases, a full disk.

The 2-rank runs are ``mpirun -n 2 python -m fullmodel run`` subprocesses; the faults
are placed with the test hook ``CHUTEFLOW_FAULT`` (``fullmodel.batch``).
"""

import json
import os
import pathlib
import re
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest
from mpi4py import MPI

from fullmodel.batch import EXIT_BAD_INPUT, EXIT_CHECKPOINTED, EXIT_FAILED
from fullmodel.case import Case

pytestmark = [pytest.mark.serial, pytest.mark.slow]  # they launch their own mpirun

CASE = """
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
[initial]
amplitude = 0.05
mode_y = 2
[time]
t_end = {t_end}
dt_initial = 0.2
dt_max = 0.25
[solver]
stokes = "factored"
# The solvers keep factorizations across steps, which a restart resets: the continued run
# equals the uninterrupted one to solver tolerance, so that is set below the 1e-10 the
# tests ask for, and the step tolerances are off (with them the two runs' solves stop at
# different fractions of a step's change: they agree to ~1e-7 h0).
rtol = 1e-12
newton_rtol = 1e-12
step_rtol = 0.0
newton_step_rtol = 0.0
[output]
directory = "{directory}"
series_interval = {series_interval}
xdmf_interval = 1.0
checkpoint_interval = 3
"""
# Timing columns differ between runs; everything else must agree.
TIMINGS = ("stokes_time", "stokes_setup_time", "newton_time", "wall")
# Iteration counts depend on the age of the factorizations the solvers keep across steps
# (fullmodel.params.Solver), which a restart resets; the physics columns are compared.
SOLVER_HISTORY = ("stokes_iterations", "newton_iterations")


def _env(**extra):
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1", OPENBLAS_NUM_THREADS="1",
               OMP_NUM_THREADS="1")
    env.pop("CHUTEFLOW_FAULT", None)
    env.update(extra)
    return env


def _mpirun(*args, n=2):
    return ["mpirun", "-n", str(n), sys.executable, "-m", "fullmodel", *map(str, args)]


def run2(*args, timeout=300, **env):
    return subprocess.run(_mpirun(*args), capture_output=True, text=True, timeout=timeout,
                          env=_env(**env))


def write_case(path, directory, t_end=2.0, series_interval=0.0, fresh_solvers=False):
    text = CASE.format(t_end=t_end, directory=directory, series_interval=series_interval)
    if fresh_solvers:  # a fresh factorization every step and Newton iteration: exact solves
        text = text.replace('stokes = "factored"', 'stokes = "direct"\nnewton_jacobian = "every"')
    path.write_text(text)
    return path


def snapshot_times(out):
    return [float(re.search(r'<Time Value="([^"]+)"', p.read_text()).group(1))
            for p in sorted(out.glob("fields_*.xdmf"))]


def result(out):
    """What a run leaves: its series (h5py only), final checkpoint and snapshots."""
    with h5py.File(out / "series.h5", "r") as f:
        cols = f["steps"].attrs["columns"].split(",")
        keep = [k for k, c in enumerate(cols) if c not in TIMINGS + SOLVER_HISTORY]
        series = {"time": f["fields/time"][:], "h": f["fields/h"][:], "A": f["fields/A"][:],
                  "steps": f["steps"][:][:, keep]}
    with h5py.File(out / "checkpoint.h5", "r") as f:
        ck = {"t": float(f.attrs["t"]), "step": int(f.attrs["step"]), "h": f["h"][:],
              "rho_keys": f["rho_keys"][:], "rho": f["rho"][:]}
    return series, ck, snapshot_times(out)


def assert_same_run(out, ref, tol=1e-10):
    (s, ck, snaps), (s0, ck0, snaps0) = result(out), ref
    assert len(s["time"]) == len(s0["time"]) and np.all(np.diff(s["time"]) > 0)
    assert np.max(np.abs(s["time"] - s0["time"])) < tol
    assert np.max(np.abs(s["h"] - s0["h"])) < tol and np.max(np.abs(s["A"] - s0["A"])) < tol
    assert s["steps"].shape == s0["steps"].shape
    assert np.array_equal(s["steps"][:, 0], np.arange(1, len(s["steps"]) + 1))
    assert np.max(np.abs(s["steps"] - s0["steps"])) < tol
    assert ck["step"] == ck0["step"] and abs(ck["t"] - ck0["t"]) < tol
    assert np.array_equal(ck["rho_keys"], ck0["rho_keys"])
    assert np.max(np.abs(ck["h"] - ck0["h"])) < tol
    assert np.max(np.abs(ck["rho"] - ck0["rho"])) < tol
    assert snaps == pytest.approx(snaps0, abs=tol)
    assert not list((out / ".tmp").glob("*"))
    return max(np.max(np.abs(s["h"] - s0["h"])), np.max(np.abs(ck["rho"] - ck0["rho"])))


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted 2-rank run (the same partition as the interrupted ones)."""
    base = tmp_path_factory.mktemp("reference")
    out = base / "out"
    case = write_case(base / "case.toml", out)
    done = run2("run", case)
    assert done.returncode == 0, done.stderr
    return result(out)


# SIGKILL (what the OOM killer, a node failure or the scheduler's second signal sends) at
# moments in different phases; each run is then continued with --restart.
@pytest.mark.parametrize("fault", ["step:5", "checkpoint-write:2", "xdmf-write:2"])
def test_a_run_killed_at_any_moment_continues_as_the_uninterrupted_run(
        tmp_path, reference, fault):
    out = tmp_path / "out"
    case = write_case(tmp_path / "case.toml", out)
    killed = run2("run", case, CHUTEFLOW_FAULT=fault)
    assert killed.returncode not in (0, 1, 2, 75), killed.stderr  # died by the signal
    # What the killed run left is readable: by h5py, the plots, and --restart.
    with h5py.File(out / "series.h5", "r") as f:
        assert f["fields/time"].shape[0] >= 1
    from fullmodel.plots import plot_run

    assert all(p.exists() for p in plot_run(out))
    with h5py.File(out / "checkpoint.h5", "r") as f:
        assert f.attrs["complete"] and f.attrs["step"] % 3 == 0
    again = run2("run", out / "case.toml", "--output", out, "--restart")
    assert again.returncode == 0, again.stderr
    assert "Traceback" not in again.stderr
    assert assert_same_run(out, reference) < 1e-10


def test_a_journal_cut_by_a_kill_keeps_its_complete_records(tmp_path):
    """A kill half-way through a journal record (phase "series-write") leaves a cut
    frame: it is ignored, the complete ones are folded into series.h5 by a rename."""
    from fullmodel.output import JOURNAL, journal_frame, read_journal, read_series, rebuild_series

    with h5py.File(tmp_path / "series.h5", "w", libver="latest") as f:
        f.create_dataset("fields/time", (0,), maxshape=(None,), dtype="f8")
        for name in ("h", "A", "Jx", "Jy"):
            f.create_dataset(f"fields/{name}", (0, 2, 3), maxshape=(None, 2, 3), dtype="f8")
        f.create_dataset("steps", (0, 16), maxshape=(None, 16), dtype="f8")
        f["steps"].attrs["columns"] = ",".join(f"c{k}" for k in range(16))
    frames = [journal_frame(b"F", np.r_[t, np.full(24, t)]) for t in (0.0, 0.5, 1.0)]
    frames += [journal_frame(b"S", np.r_[k, np.zeros(15)]) for k in (1, 2)]
    data = b"".join(frames)
    (tmp_path / JOURNAL).write_bytes(data + frames[0][:17])  # a frame cut short
    assert len(read_journal(tmp_path / JOURNAL)) == 5
    corrupt = bytearray(data)
    corrupt[len(frames[0]) + 30] ^= 1  # a flipped byte in the second frame
    (tmp_path / "bad").write_bytes(bytes(corrupt))
    assert len(read_journal(tmp_path / "bad")) == 1
    assert list(read_series(tmp_path)["time"]) == [0.0, 0.5, 1.0]
    rebuild_series(tmp_path, keep_before=(1.0, 1))  # a restart at t = 1, step 1
    assert not (tmp_path / JOURNAL).exists()
    with h5py.File(tmp_path / "series.h5", "r") as f:
        assert list(f["fields/time"][:]) == [0.0, 0.5] and f["fields/h"][1, 1, 2] == 0.5
        assert list(f["steps"][:, 0]) == [1.0]


def _wait_for(proc, pattern, lines, timeout=120):
    """Read proc's stderr until a line matches; returns the match."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if not line:
            break
        lines.append(line)
        found = re.search(pattern, line)
        if found:
            return found
    raise AssertionError("never saw " + pattern + ":\n" + "".join(lines))


def _rank_pids(mpirun_pid):
    """The python ranks under an mpirun (its children)."""
    children = pathlib.Path(f"/proc/{mpirun_pid}/task/{mpirun_pid}/children")
    return [int(p) for p in children.read_text().split()]


def test_sigusr1_and_sigterm_stop_with_a_checkpoint_and_exit_75(tmp_path, reference):
    """SIGUSR1 to mpirun (it forwards it), then SIGTERM to every rank (as a scheduler
    sends it at the time limit): each stops after a step with a checkpoint and exit code
    75; the twice-continued run equals the uninterrupted one."""
    out = tmp_path / "out"
    case = write_case(tmp_path / "case.toml", out)
    for args, sig, to_ranks in (((case,), signal.SIGUSR1, False),
                                ((out / "case.toml", "--output", out, "--restart"),
                                 signal.SIGTERM, True)):
        proc = subprocess.Popen(_mpirun("run", *args), stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, env=_env())
        lines = []
        first = None
        while True:  # two steps into this job
            step = int(_wait_for(proc, r"step (\d+) ", lines).group(1))
            first = step if first is None else first
            if step >= first + 1:
                break
        for pid in (_rank_pids(proc.pid) if to_ranks else [proc.pid]):
            os.kill(pid, sig)
        stdout, stderr = proc.communicate(timeout=120)
        stderr = "".join(lines) + stderr
        assert proc.returncode == EXIT_CHECKPOINTED, stderr
        assert f"{sig.name} received" in stderr and "Traceback" not in stderr
        assert re.search(r"wall [\d.]+ s  left ~\d+:\d\d:\d\d", stderr)  # the estimate
        import json

        summary = json.loads(stdout)
        assert summary["status"] == "checkpointed" and summary["t"] < 2.0 - 1e-9
        with h5py.File(out / "checkpoint.h5", "r") as f:
            assert int(f.attrs["step"]) == summary["steps"] >= step
    done = run2("run", out / "case.toml", "--output", out, "--restart")
    assert done.returncode == 0, done.stderr
    assert assert_same_run(out, reference) < 1e-10


def test_wall_time_stops_before_the_budget_and_the_run_continues(tmp_path, capsys):
    """--wall-time stops at a step boundary from the measured step cost (exit 75); the
    continued run ends where the uninterrupted one does (one rank, in process)."""
    from fullmodel.batch import START
    from fullmodel.cli import main
    from fullmodel.runner import run_case

    ref_out = tmp_path / "ref"
    # Long enough (120 steps) that the 6 s budget ends it early.  Over 120 steps the kept
    # factorizations' solver tolerance adds up to 2e-10 in h; this test is about the stop,
    # so it solves exactly (the kill tests above check continuation with kept ones).
    ref_case = Case.from_toml(write_case(tmp_path / "ref.toml", ref_out, t_end=30.0,
                                         fresh_solvers=True))
    assert run_case(ref_case, comm=MPI.COMM_SELF)[0] == 0
    ref = result(ref_out)
    out = tmp_path / "out"
    case = write_case(tmp_path / "case.toml", out, t_end=30.0, fresh_solvers=True)
    # A budget that the setup nearly spends: the run must stop early, cleanly.
    budget = time.monotonic() - START + 6.0
    t0 = time.monotonic()
    code = main(["run", str(case), "--wall-time", f"00:00:{budget:.0f}"])
    assert code == EXIT_CHECKPOINTED
    assert time.monotonic() - START < budget + 1.0  # before the budget was spent
    captured = capsys.readouterr()
    assert "wall-time" in captured.err and time.monotonic() - t0 > 0
    with h5py.File(out / "checkpoint.h5", "r") as f:
        assert 0 < f.attrs["t"] < 30.0
    assert main(["run", str(out / "case.toml"), "--output", str(out), "--restart"]) == 0
    assert assert_same_run(out, ref) < 1e-10


def test_bad_wall_time_is_refused():
    from fullmodel.cli import main

    with pytest.raises(SystemExit) as info:
        main(["run", "x.toml", "--wall-time", "1:xx:00"])
    assert info.value.code == 2


@pytest.mark.parametrize("table,message", [
    ({"inlet": {"J0": 0.05}}, "inlet.J0 = 0.05: no fluidized inflow state"),
    ({"mesh": {"ends": "walls"}, "initial": {"h0": 1.0}},
     "physics.delta0 = 1.5: no fluidized column state of thickness initial.h0 = 1"),
    ({"initial": {"amplitude": 0.3}, "time": {"h_min_factor": 0.8}},
     "initial.amplitude = 0.3: the initial surface spans"),
])
def test_impossible_cases_exit_2_with_one_message_before_writing(tmp_path, capsys, table,
                                                                 message):
    from fullmodel.output import _toml

    out = tmp_path / "out"
    data = {"mesh": {"nx": 3, "ny": 2, "nz": 2}, "solver": {"stokes": "direct"},
            "output": {"directory": str(out)}}
    for name, values in table.items():
        data[name] = data.get(name, {}) | values
    path = tmp_path / "case.toml"
    path.write_text(_toml(data))
    if "J0" in message:  # on 2 ranks: still one message, the same exit code
        done = subprocess.run(_mpirun("run", path), capture_output=True, text=True,
                              timeout=300, env=_env())
        code, err = done.returncode, done.stderr
    else:
        from fullmodel.cli import main

        code = main(["run", str(path)])
        err = capsys.readouterr().err
    assert code == EXIT_BAD_INPUT, err
    errors = [ln for ln in err.splitlines() if "python -m fullmodel" in ln]
    assert len(errors) == 1 and message in errors[0], err
    assert "Traceback" not in err
    assert not out.exists()


def test_a_sweep_records_an_impossible_case_and_runs_the_others(tmp_path):
    import csv

    from fullmodel.cli import main

    sweep = tmp_path / "sweep.toml"
    sweep.write_text(CASE.format(t_end=0.4, directory=tmp_path / "sweep", series_interval=0.0)
                     + '\n[sweep]\n"inlet.J0" = [0.05, 2.0]\n')
    assert main(["run", str(sweep)]) == EXIT_BAD_INPUT
    with open(tmp_path / "sweep/summary.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["status"] for r in rows] == ["invalid", "done"]
    assert "inlet.J0 = 0.05" in rows[0]["error"] and rows[1]["error"] == ""
    assert not (tmp_path / "sweep/run_000/series.h5").exists()
    assert (tmp_path / "sweep/run_001/series.h5").exists()


def test_restart_continues_a_sweep_skipping_its_finished_cases(tmp_path, capsys):
    import csv
    import json

    from fullmodel.cli import main

    sweep = tmp_path / "sweep.toml"
    sweep.write_text(CASE.format(t_end=0.4, directory=tmp_path / "sweep", series_interval=0.0)
                     + '\n[sweep]\n"inlet.eps" = [0.0, 0.1]\n')
    assert main(["run", str(sweep), "--index", "0"]) == 0
    capsys.readouterr()
    stamp = (tmp_path / "sweep/run_000/series.h5").stat().st_mtime_ns
    assert main(["run", str(sweep), "--restart"]) == 0  # case 1 starts, case 0 is done
    assert [row["index"] for row in json.loads(capsys.readouterr().out)] == [1]
    assert (tmp_path / "sweep/run_000/series.h5").stat().st_mtime_ns == stamp
    with open(tmp_path / "sweep/summary.csv") as fh:
        assert [r["status"] for r in csv.DictReader(fh)] == ["done", "done"]


def test_two_ranks_failing_alike_print_one_error_and_exit_alike(tmp_path):
    out = tmp_path / "out"
    case = write_case(tmp_path / "case.toml", out)
    done = run2("run", case, CHUTEFLOW_FAULT="step:2:raise", CHUTEFLOW_FAULT_RANK="-1")
    assert done.returncode == EXIT_FAILED, done.stderr
    errors = [ln for ln in done.stderr.splitlines() if ln.startswith("python -m fullmodel")]
    assert errors == ["python -m fullmodel: rank 0: RuntimeError: injected fault at step 2"]


def test_a_full_disk_stops_with_a_clear_error_and_keeps_the_last_checkpoint(
        tmp_path, capsys, monkeypatch):
    from fullmodel import batch
    from fullmodel.cli import main

    out = tmp_path / "out"
    case = write_case(tmp_path / "case.toml", out)
    monkeypatch.setenv("CHUTEFLOW_FAULT", "checkpoint-write:2:enospc")
    monkeypatch.setattr(batch, "_counts", batch.collections.Counter())
    assert main(["run", str(case)]) == EXIT_FAILED
    printed = capsys.readouterr()
    err = printed.err
    assert "Traceback" not in err
    summary = json.loads(printed.out)  # a failed run's summary has its figures too
    assert summary["status"] == "failed" and summary["steps"] == 6 and summary["wall"] > 0
    errors = [ln for ln in err.splitlines() if ln.startswith("python -m fullmodel")]
    assert len(errors) == 1 and "the disk is full" in errors[0], err
    assert "the last good checkpoint is kept" in errors[0]
    with h5py.File(out / "checkpoint.h5", "r") as f:
        assert f.attrs["step"] == 3 and f.attrs["complete"]
    assert not (out / "checkpoint.h5.tmp").exists()
    with h5py.File(out / "series.h5", "r") as f:
        assert f["steps"].shape[0] == 6


def test_a_read_only_output_folder_is_refused_before_the_run(tmp_path, capsys):
    from fullmodel.cli import main

    case = write_case(tmp_path / "case.toml", "/sys/chuteflow/out")
    assert main(["run", str(case)]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "not writable" in err and "Traceback" not in err


def test_a_stale_jit_cache_entry_is_removed_and_the_run_compiles(tmp_path):
    """A killed compile leaves libffcx_*.c without its .c.cached: FFCx's next compile of
    that form would wait 10 s and fail ("JIT compilation timed out")."""
    env = _env(XDG_CACHE_HOME=str(tmp_path / "cache"))
    cmd = [sys.executable, "-m", "fullmodel", "column", "--h", "4.1", "--delta", "1.2",
           "--json", "--n", "16"]
    assert subprocess.run(cmd, capture_output=True, env=env, timeout=600).returncode == 0
    cache = tmp_path / "cache/fenics"
    entries = sorted(cache.glob("libffcx_forms_*.c.cached"))
    assert entries
    for ready in entries:  # as a killed compile leaves them: .c only, old
        stem = ready.name[: -len(".c.cached")]
        for p in cache.glob(stem + ".*"):
            if p.suffix != ".c":
                p.unlink()
        os.utime(cache / (stem + ".c"), (time.time() - 3600,) * 2)
    t0 = time.monotonic()
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr
    assert "timed out" not in done.stderr and "stale FFCx JIT cache" in done.stderr
    assert all(p.exists() for p in entries)  # compiled again
    assert time.monotonic() - t0 < 120

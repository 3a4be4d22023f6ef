"""Files of a full-model run, written so that no crash — SIGKILL at any moment
included — leaves one unreadable or half-written.

In ``output.directory``:

``case.toml``
    The validated case, every key explicit (``Case.to_dict()``).
``series.h5`` (h5py, rank 0)
    ``fields/``: ``time`` (n), ``h``, ``A``, ``Jx``, ``Jy`` (n, ny+1, nx+1) on the column
    grid (``x``, ``y`` attributes): the surface, the amplitude A = (2/h) ∫ (1-ρ)
    sin(πz/2h) dz measured from ρ, the depth-integrated fluxes; all at the same time
    (the state a Stokes solve was made for).  ``steps/``: one row per accepted step:
    ``step t dt attempts stokes_iterations stokes_time stokes_setup_time
    newton_iterations newton_time mass volume mass_error Q_in Q_in_face Q_out wall``.
    Attributes: the case's parameters (``Case.flat()``, dotted keys), h0, the column
    state's A and Jx, the number of ranks.  The file is never open for writing in
    place (HDF5 leaves an "open for write" flag in a file whose writer is killed, and
    then refuses to open it): every record is appended to ``series.journal``, and
    ``series.h5`` is rebuilt from its previous version and the journal into a temporary
    copy that replaces it by a rename — at every checkpoint, at the end, and when the
    run stops.  So ``series.h5`` is always a complete HDF5 file, at most one checkpoint
    interval behind; :func:`read_series` adds the journal's records (``fullmodel.plots``
    uses it).
``series.journal``
    The records since the last rebuild: frames ``CFJ1 | kind | length | float64 values
    | CRC-32``; a frame cut short by a kill fails its length or checksum and is ignored.
``fields_NNNNN.xdmf`` + ``.h5`` (dolfinx XDMFFile)
    ρ, v, p, h interpolated to P1 on the mesh of that time (the mesh moves), for
    ParaView (it opens the numbered files as one series).  Each pair is written in
    ``.tmp/`` and moved in place when complete.
``checkpoint.h5``
    The state needed to continue exactly (``Simulation.write_checkpoint``), written to
    a temporary name, flushed to disk and renamed: the previous checkpoint survives a
    crash, a full disk or a kill during the write.  It also holds when the next series
    record and XDMF snapshot are due, so that a continued run writes the records of the
    uninterrupted one.

``--restart`` rebuilds ``series.h5`` keeping the records before the checkpoint (a
killed run's later records are dropped, so every time appears once), removes the XDMF
snapshots from the checkpoint's time on and whatever ``.tmp/`` holds.
"""


from __future__ import annotations

import os
import pathlib
import re
import shutil
import struct
import time
import zlib

import h5py
import numpy as np
from dolfinx import fem
from dolfinx.io import XDMFFile

from common.logs import get_logger
from common.serialize import write_attrs

from .batch import OutputError, agree, fault_point, rank0_io

log = get_logger(__name__)

STEP_COLUMNS = ("step", "t", "dt", "attempts", "stokes_iterations", "stokes_time",
                "stokes_setup_time", "newton_iterations", "newton_time", "mass", "volume",
                "mass_error", "Q_in", "Q_in_face", "Q_out", "wall")
FIELDS = ("h", "A", "Jx", "Jy")
SERIES, JOURNAL = "series.h5", "series.journal"
_MAGIC = b"CFJ1"
_HEAD = struct.Struct("<4scI")  # magic, kind (b'F' fields, b'S' steps), payload bytes


def _toml(data: dict, prefix: str = "") -> str:
    lines, tables = [], []
    for key, value in data.items():
        if isinstance(value, dict):
            tables.append((key, value))
        elif isinstance(value, str):
            lines.append(f'{key} = "{value}"')
        elif isinstance(value, bool):
            lines.append(f"{key} = {'true' if value else 'false'}")
        else:
            lines.append(f"{key} = {value!r}")
    out = "\n".join(lines) + ("\n" if lines else "")
    for key, value in tables:
        out += f"\n[{prefix}{key}]\n" + _toml(value, f"{prefix}{key}.")
    return out


def _fsync(path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_atomic(path, text: str) -> None:
    """Write a text file by a temporary name and a rename."""
    path = pathlib.Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


# -- the series journal -------------------------------------------------------------------
def journal_frame(kind: bytes, values) -> bytes:
    payload = np.ascontiguousarray(values, dtype="<f8").tobytes()
    head = _HEAD.pack(_MAGIC, kind, len(payload))
    return head + payload + struct.pack("<I", zlib.crc32(head + payload))


def read_journal(path) -> list[tuple[bytes, np.ndarray]]:
    """The complete frames of a journal, in order (a cut or corrupt tail is ignored)."""
    try:
        data = pathlib.Path(path).read_bytes()
    except FileNotFoundError:
        return []
    out, pos = [], 0
    while pos + _HEAD.size <= len(data):
        magic, kind, n = _HEAD.unpack_from(data, pos)
        end = pos + _HEAD.size + n
        if magic != _MAGIC or n % 8 or end + 4 > len(data):
            break
        (crc,) = struct.unpack_from("<I", data, end)
        if crc != zlib.crc32(data[pos:end]):
            break
        out.append((kind, np.frombuffer(data[pos + _HEAD.size:end], dtype="<f8").copy()))
        pos = end + 4
    return out


def _journal_records(frames, shape):
    """(fields records [(t, {name: array})], step rows [array]) of journal frames."""
    fields, steps = [], []
    n = int(np.prod(shape))
    for kind, values in frames:
        if kind == b"F" and values.size == 1 + len(FIELDS) * n:
            fields.append((float(values[0]), {name: values[1 + k * n:1 + (k + 1) * n]
                                              .reshape(shape)
                                              for k, name in enumerate(FIELDS)}))
        elif kind == b"S" and values.size == len(STEP_COLUMNS):
            steps.append(values)
    return fields, steps


def _tol(t: float) -> float:
    return 1e-12 * max(1.0, abs(t))


def rebuild_series(directory, keep_before: tuple[float, int] | None = None) -> None:
    """Fold the journal into ``series.h5`` by a temporary copy and a rename, then drop
    the journal.  Records already in the file are not repeated (times and step numbers
    only grow); ``keep_before = (t, step)`` (a restart) also drops every record at or
    after time t and every step row after ``step``."""
    d = pathlib.Path(directory)
    series, journal, tmp = d / SERIES, d / JOURNAL, d / (SERIES + ".tmp")
    frames = read_journal(journal)
    if not frames and keep_before is None:
        journal.unlink(missing_ok=True)
        return
    tmp.unlink(missing_ok=True)
    try:
        shutil.copyfile(series, tmp)
        _fold_into(tmp, frames, keep_before)
        _fsync(tmp)
    except BaseException:
        tmp.unlink(missing_ok=True)  # series.h5 itself is untouched
        raise
    os.replace(tmp, series)
    journal.unlink(missing_ok=True)


def _fold_into(tmp, frames, keep_before) -> None:
    with h5py.File(tmp, "a", libver="latest") as f:
        fdat, steps = f["fields"], f["steps"]
        shape = fdat["h"].shape[1:]
        if keep_before is not None:
            t, step = keep_before
            keep = int(np.count_nonzero(fdat["time"][:] < t - _tol(t)))
            for name in ("time", *FIELDS):
                fdat[name].resize(keep, axis=0)
            keep = int(np.count_nonzero(steps[:, 0] <= step)) if steps.shape[0] else 0
            steps.resize(keep, axis=0)
        fields, rows = _journal_records(frames, shape)
        last_t = fdat["time"][-1] if fdat["time"].shape[0] else -np.inf
        last_step = steps[-1, 0] if steps.shape[0] else -np.inf
        fault_point("series-rebuild")
        new = [(t, v) for t, v in fields if t > last_t + _tol(t)
               and (keep_before is None or t < keep_before[0] - _tol(keep_before[0]))]
        if new:
            n0 = fdat["time"].shape[0]
            for name in ("time", *FIELDS):
                fdat[name].resize(n0 + len(new), axis=0)
            fdat["time"][n0:] = [t for t, _ in new]
            for name in FIELDS:
                fdat[name][n0:] = np.stack([v[name] for _, v in new])
        new = [r for r in rows if r[0] > last_step
               and (keep_before is None or r[0] <= keep_before[1])]
        if new:
            n0 = steps.shape[0]
            steps.resize(n0 + len(new), axis=0)
            steps[n0:] = np.stack(new)


def read_series(directory) -> dict:
    """Everything a run has recorded: ``series.h5`` and the journal's later records.

    Returns ``{"attrs", "x", "y", "time", "h", "A", "Jx", "Jy", "steps", "columns"}``
    (numpy arrays; ``steps`` one row per accepted step, ``columns`` their names)."""
    d = pathlib.Path(directory)
    path = d / SERIES
    if not path.exists():
        raise FileNotFoundError(f"{path}: no series.h5 (is this a full-model run folder?)")
    with h5py.File(path, "r") as f:
        out = {"attrs": dict(f.attrs), "time": f["fields/time"][:]}
        fields = f["fields"]
        out["x"] = np.asarray(fields.attrs.get("x", [])) if "x" in fields.attrs else None
        out["y"] = np.asarray(fields.attrs.get("y", [])) if "y" in fields.attrs else None
        for name in FIELDS:
            if name in fields:
                out[name] = fields[name][:]
        if "steps" in f:
            out["steps"] = f["steps"][:]
            out["columns"] = f["steps"].attrs["columns"].split(",")
    if "h" not in out:
        return out
    fields, rows = _journal_records(read_journal(d / JOURNAL), out["h"].shape[1:])
    last_t = out["time"][-1] if out["time"].size else -np.inf
    new = [(t, v) for t, v in fields if t > last_t + _tol(t)]
    if new:
        out["time"] = np.concatenate([out["time"], [t for t, _ in new]])
        for name in FIELDS:
            out[name] = np.concatenate([out[name], np.stack([v[name] for _, v in new])])
    if "steps" in out:
        last = out["steps"][-1, 0] if out["steps"].shape[0] else -np.inf
        new = [r for r in rows if r[0] > last]
        if new:
            out["steps"] = np.concatenate([out["steps"], np.stack(new)])
    return out


def step_costs(steps: np.ndarray, columns: list[str], first: int | None = None,
               last: int | None = None) -> dict:
    """Cost statistics of a run's steps numbered first..last (inclusive; default all) from
    its step records (``read_series``: ``steps``, ``columns``): wall time and the timer
    regions per step, the refactorizations (steps whose Stokes set-up exceeded 3x the
    window's median), Stokes and Newton iterations."""
    col = {name: steps[:, i] for i, name in enumerate(columns)}
    first = int(col["step"].min()) if first is None else first
    last = int(col["step"].max()) if last is None else last
    sel = (col["step"] >= first) & (col["step"] <= last)
    if not sel.any():
        raise ValueError(f"no steps numbered {first}..{last} in this run")
    wall, dt = col["wall"][sel], col["dt"][sel]
    setup, solve = col["stokes_setup_time"][sel], col["stokes_time"][sel]
    newton = col["newton_time"][sel]
    refactorized = setup > 3 * np.median(setup)
    n = int(sel.sum())
    return {
        "steps": [int(col["step"][sel][0]), int(col["step"][sel][-1])], "count": n,
        "t": [float(col["t"][sel][0] - dt[0]), float(col["t"][sel][-1])],
        "simulated_time": float(dt.sum()), "mean_dt": float(dt.mean()),
        "seconds_per_step": float(wall.mean()),
        "seconds_per_simulated_time": float(wall.sum() / dt.sum()),
        "simulated_time_per_wall_second": float(dt.sum() / wall.sum()),
        "timers_per_step": {"stokes_setup": float(setup.mean()),
                            "stokes_solve": float(solve.mean()),
                            "newton": float(newton.mean()),
                            "other": float((wall - setup - solve - newton).mean())},
        "factorizations": int(refactorized.sum()),
        "steps_per_factorization": float(n / max(refactorized.sum(), 1)),
        "factorization_step_setup_mean": float(setup[refactorized].mean())
        if refactorized.any() else None,
        "refill_step_setup_mean": float(setup[~refactorized].mean())
        if (~refactorized).any() else None,
        "stokes_iterations_mean": float(col["stokes_iterations"][sel].mean()),
        "stokes_iterations_max": int(col["stokes_iterations"][sel].max()),
        "newton_iterations_mean": float(col["newton_iterations"][sel].mean()),
    }


def _time_of_snapshot(xdmf: pathlib.Path) -> float | None:
    found = re.search(r'<Time Value="([^"]+)"', xdmf.read_text())
    return None if found is None else float(found.group(1))


class RunOutput:
    """Observer of a :class:`fullmodel.simulation.Simulation` that writes its files.

    File operations run on rank 0 and their errors are raised on every rank as
    :class:`fullmodel.batch.OutputError` (the run then stops with exit code 1)."""

    def __init__(self, directory, *, overwrite: bool = False, restart: bool = False):
        self.directory = pathlib.Path(directory)
        self.overwrite, self.restart = overwrite, restart
        self._journal = None
        self._next_series = 0.0
        self._next_xdmf = 0.0
        self._boundary = (0.0, 0.0)
        self._snapshots = 0
        self._last_series_time = -np.inf
        self._closed = False
        self.checkpoint_wall = 0.0

    # -- observer interface -----------------------------------------------------------------
    def start(self, sim) -> None:
        comm = sim.comm
        self._snapshots = rank0_io(comm, lambda: self._prepare(sim),
                                   f"output {self.directory}")
        self._last_xdmf_time = -np.inf
        out = sim.case.output
        due = getattr(sim, "restart_attrs", {}) if self.restart else {}
        self._next_series = float(due.get("output.next_series", sim.t))
        self._next_xdmf = float(due.get("output.next_xdmf", sim.t))
        self._boundary = (self._next_series, self._next_xdmf)
        self._xdmf_interval = out.xdmf_interval
        self._series_interval = out.series_interval
        self._P1 = fem.FunctionSpace(sim.chute.msh, ("Lagrange", 1))
        self._P1v = fem.VectorFunctionSpace(sim.chute.msh, ("Lagrange", 1))
        self._rho1 = fem.Function(self._P1, name="rho")
        self._v1 = fem.Function(self._P1v, name="velocity")

    def flow(self, sim) -> None:
        """Called after every Stokes solve: the state (ρ, v, p, h) is consistent at sim.t."""
        if not hasattr(self, "_P1") or self._closed:
            return  # not started, or the run has ended (a later diagnostic solve)
        eps = _tol(sim.t)
        if sim.t >= self._next_series - eps:
            self._write_series(sim)
            step = self._series_interval
            self._next_series = sim.t + step if step > 0 else sim.t
        if self._xdmf_interval > 0 and sim.t >= self._next_xdmf - eps:
            self.write_fields(sim)
            self._next_xdmf = sim.t + self._xdmf_interval
        elif self._xdmf_interval == 0 and self._snapshots == 0:
            self.write_fields(sim)

    def step(self, sim, record) -> None:
        # What is due at this step boundary (before the records of its time are written):
        # the checkpoint keeps it.
        self._boundary = (self._next_series, self._next_xdmf)
        row = [getattr(record, c) for c in STEP_COLUMNS]
        rank0_io(sim.comm, lambda: self._append(b"S", row), f"{self.directory / JOURNAL}")
        if record.step % sim.case.output.checkpoint_interval == 0:
            sim.last_checkpoint = self.checkpoint(sim)

    def end(self, sim) -> None:
        if not sim.flow_current:
            sim.solve_flow()  # calls self.flow, which records the final state if due
        if not self._recorded(sim):
            self._write_series(sim)
        if sim.t > self._last_xdmf_time + _tol(sim.t):
            self.write_fields(sim)
        sim.last_checkpoint = self.checkpoint(sim)
        self.close(sim)

    def stop(self, sim) -> None:
        """A stop request: the run checkpointed at this step boundary and stops."""
        if sim.last_checkpoint_step != sim.step_count:
            sim.last_checkpoint = self.checkpoint(sim)
        self.close(sim)

    def abort(self, sim) -> None:
        """The run stopped with an error: fold the journal into series.h5 (its records
        stay readable); never raises."""
        try:
            self.close(sim)
        except Exception as exc:  # noqa: BLE001 - the run's own error is the one to report
            log.warning("could not rebuild the series: %s", exc)

    def close(self, sim) -> None:
        if self._closed:
            return
        self._closed = True
        rank0_io(sim.comm, lambda: self._fold(reopen=False), f"{self.directory / SERIES}")

    def _fold(self, reopen: bool = True) -> None:
        """Rank 0: the journal into series.h5 (the journal starts afresh)."""
        if self._journal is not None:
            self._journal.close()
            self._journal = None
        if (self.directory / SERIES).exists():
            rebuild_series(self.directory)
        if reopen:
            self._journal = open(self.directory / JOURNAL, "ab")

    def checkpoint(self, sim) -> str:
        """The checkpoint (with what is due next) after the series is rebuilt: a kill
        between the two leaves the previous checkpoint and a longer series, which a
        restart cuts back."""
        t0 = time.perf_counter()
        path = self.directory / "checkpoint.h5"
        if not self._closed:
            rank0_io(sim.comm, self._fold, f"{self.directory / SERIES}")
        sim.write_checkpoint(path, extra={"output.next_series": self._boundary[0],
                                          "output.next_xdmf": self._boundary[1]})
        self.checkpoint_wall = max(self.checkpoint_wall, time.perf_counter() - t0)
        return str(path)

    # -- files ------------------------------------------------------------------------------
    def _prepare(self, sim) -> int:
        """Rank 0: the folder, the series (new, or cut back to the checkpoint on restart)
        and case.toml; returns the number of XDMF snapshots kept."""
        d = self.directory
        d.mkdir(parents=True, exist_ok=True)
        series = d / SERIES
        if series.exists() and not (self.overwrite or self.restart):
            raise FileExistsError(f"{series} exists (a previous run); choose another "
                                  f"output.directory, pass --overwrite, or --restart")
        tmp_dir = d / ".tmp"
        if tmp_dir.exists():  # a killed run's half-written files
            shutil.rmtree(tmp_dir)
        tmp_dir.mkdir()
        for stale in (d / (SERIES + ".tmp"), d / "checkpoint.h5.tmp", d / "case.toml.tmp"):
            stale.unlink(missing_ok=True)
        if self.restart and series.exists():
            rebuild_series(d, keep_before=(sim.t, sim.step_count))
            kept = self._drop_snapshots_after(sim.t)
        else:
            for old in d.glob("fields_*"):
                old.unlink()
            (d / JOURNAL).unlink(missing_ok=True)
            self._create_series(series, sim)
            write_atomic(d / "case.toml", _toml(sim.case.to_dict()))
            kept = 0
        self._journal = open(d / JOURNAL, "ab")
        return kept

    def _create_series(self, path, sim) -> None:
        g = sim.grid
        tmp = path.with_name(path.name + ".tmp")
        with h5py.File(tmp, "w", libver="latest") as f:
            write_attrs(f, sim.case.flat())
            f.attrs.update({"h0": sim.h0, "column_A": sim.column.A,
                            "column_Jx": sim.column.Jx, "ranks": sim.comm.size})
            fields = f.create_group("fields")
            fields.attrs["x"] = g.x[: g.nx + 1]
            fields.attrs["y"] = g.y[:: g.nx + 1]
            fields.attrs["layout"] = "[time, j, i] at (x[i], y[j])"
            fields.create_dataset("time", (0,), maxshape=(None,), dtype="f8", chunks=(256,))
            shape = (g.ny + 1, g.nx + 1)
            for name in FIELDS:
                fields.create_dataset(name, (0, *shape), maxshape=(None, *shape),
                                      dtype="f8", chunks=(1, *shape))
            steps = f.create_dataset("steps", (0, len(STEP_COLUMNS)),
                                     maxshape=(None, len(STEP_COLUMNS)), dtype="f8",
                                     chunks=(256, len(STEP_COLUMNS)))
            steps.attrs["columns"] = ",".join(STEP_COLUMNS)
        _fsync(tmp)
        os.replace(tmp, path)

    def _drop_snapshots_after(self, t: float) -> int:
        """On restart: remove the XDMF snapshots from the checkpoint's time on (a crashed
        run's tail; the continued run writes its own) and any ``.h5`` without its
        ``.xdmf``; returns the number of snapshots kept."""
        kept = 0
        for xdmf in sorted(self.directory.glob("fields_*.xdmf")):
            time_ = _time_of_snapshot(xdmf)
            if time_ is None or time_ >= t - _tol(t):
                xdmf.unlink()
                xdmf.with_suffix(".h5").unlink(missing_ok=True)
            else:
                kept += 1
        for h5 in self.directory.glob("fields_*.h5"):
            if not h5.with_suffix(".xdmf").exists():
                h5.unlink()
        return kept

    def _append(self, kind: bytes, values) -> None:
        """Rank 0: one journal frame (written in two halves around the test hook)."""
        frame = journal_frame(kind, values)
        half = len(frame) // 2
        self._journal.write(frame[:half])
        if "CHUTEFLOW_FAULT" in os.environ:
            self._journal.flush()
            fault_point("series-write")
        self._journal.write(frame[half:])
        self._journal.flush()

    def _recorded(self, sim) -> bool:
        return abs(self._last_series_time - sim.t) <= _tol(sim.t)

    def _write_series(self, sim) -> None:
        A = sim.grid.as_grid(sim.forms.amplitude())  # collective
        self._last_series_time = sim.t
        g = sim.grid

        def write():
            values = np.concatenate([[sim.t], g.as_grid(sim.surface.h).ravel(), A.ravel(),
                                     g.as_grid(sim.fluxes.Jx).ravel(),
                                     g.as_grid(sim.fluxes.Jy).ravel()])
            self._append(b"F", values)

        rank0_io(sim.comm, write, f"{self.directory / JOURNAL}")

    def write_fields(self, sim) -> None:
        """One XDMF snapshot of ρ, v, p, h (P1) on the current mesh (collective)."""
        comm = sim.comm
        name = f"fields_{self._snapshots:05d}"
        tmp_dir = self.directory / ".tmp"
        self._rho1.interpolate(sim.rho)
        self._v1.interpolate(sim.u)
        error = None
        try:
            with XDMFFile(comm, str(tmp_dir / f"{name}.xdmf"), "w") as xdmf:
                xdmf.write_mesh(sim.chute.msh)
                fault_point("xdmf-write")
                for fun in (self._rho1, self._v1, sim.p, sim.h_fun):
                    xdmf.write_function(fun, sim.t)
        except Exception as exc:  # noqa: BLE001 - agreed on below
            error = f"{type(exc).__name__}: {exc}"

        error = agree(comm, error)
        if error is not None:
            raise OutputError(f"XDMF snapshot {tmp_dir / name}: {error}")

        def move():
            os.replace(tmp_dir / f"{name}.h5", self.directory / f"{name}.h5")
            os.replace(tmp_dir / f"{name}.xdmf", self.directory / f"{name}.xdmf")

        rank0_io(comm, move, f"XDMF snapshot {self.directory / name}")
        self._snapshots += 1
        self._last_xdmf_time = sim.t

"""Files of a full-model run, written so that a crash never leaves one unreadable.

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
    state's A and Jx, the number of ranks.  The file is in HDF5's SWMR mode (libver
    'latest'): every record is flushed, and a reader — or a crash — sees a consistent
    file holding the records flushed so far.
``fields_NNNNN.xdmf`` + ``.h5`` (dolfinx XDMFFile)
    ρ, v, p, h interpolated to P1 on the mesh of that time (the mesh moves), for
    ParaView (it opens the numbered files as one series).  Each pair is written in
    ``.tmp/`` and moved in place when complete.
``checkpoint.h5``
    The state needed to continue exactly (``Simulation.write_checkpoint``), written to
    a temporary name and renamed: the previous checkpoint survives a crash during
    the write.
"""

from __future__ import annotations

import os
import pathlib

import numpy as np
from dolfinx import fem
from dolfinx.io import XDMFFile

from thinlayer.logs import get_logger

log = get_logger(__name__)

STEP_COLUMNS = ("step", "t", "dt", "attempts", "stokes_iterations", "stokes_time",
                "stokes_setup_time", "newton_iterations", "newton_time", "mass", "volume",
                "mass_error", "Q_in", "Q_in_face", "Q_out", "wall")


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


class RunOutput:
    """Observer of a :class:`fullmodel.simulation.Simulation` that writes its files."""

    def __init__(self, directory, *, overwrite: bool = False, restart: bool = False):
        self.directory = pathlib.Path(directory)
        self.overwrite, self.restart = overwrite, restart
        self._series = None
        self._next_series = 0.0
        self._next_xdmf = 0.0
        self._snapshots = 0
        self._closed = False

    # -- observer interface -----------------------------------------------------------------
    def start(self, sim) -> None:
        comm = sim.comm
        error = None
        if comm.rank == 0:
            try:
                self._prepare(sim)
            except Exception as exc:  # report on every rank, not just rank 0
                error = f"{type(exc).__name__}: {exc}"
        error = comm.bcast(error, root=0)
        if error:
            raise RuntimeError(f"output {self.directory}: {error}")
        self._snapshots = comm.bcast(self._snapshots, root=0)
        self._last_xdmf_time = -np.inf
        out = sim.case.output
        self._next_series = sim.t
        self._next_xdmf = sim.t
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
        eps = 1e-12 * max(1.0, abs(sim.t))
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
        if sim.comm.rank == 0:
            row = [getattr(record, c) for c in STEP_COLUMNS]
            self._append(self._series["steps"], np.array(row, dtype=np.float64))
            self._series.flush()
        if record.step % sim.case.output.checkpoint_interval == 0:
            sim.last_checkpoint = self.checkpoint(sim)

    def end(self, sim) -> None:
        if not sim.flow_current:
            sim.solve_flow()  # calls self.flow, which records the final state if due
        if not self._recorded(sim):
            self._write_series(sim)
        if sim.t > self._last_xdmf_time + 1e-12 * max(1.0, abs(sim.t)):
            self.write_fields(sim)
        sim.last_checkpoint = self.checkpoint(sim)
        self._closed = True
        if sim.comm.rank == 0 and self._series is not None:
            self._series.close()
            self._series = None

    def abort(self, sim) -> None:
        """The run stopped with an error: close the series (its records stay readable)."""
        self._closed = True
        if sim.comm.rank == 0 and self._series is not None:
            self._series.close()
            self._series = None

    def checkpoint(self, sim) -> str:
        path = self.directory / "checkpoint.h5"
        sim.write_checkpoint(path)
        return str(path)

    # -- files ------------------------------------------------------------------------------
    def _prepare(self, sim) -> None:
        import h5py

        d = self.directory
        d.mkdir(parents=True, exist_ok=True)
        series = d / "series.h5"
        if series.exists() and not (self.overwrite or self.restart):
            raise FileExistsError(f"{series} exists (a previous run); choose another "
                                  f"output.directory, pass --overwrite, or --restart")
        (d / ".tmp").mkdir(exist_ok=True)
        if self.restart and series.exists():
            self._series = h5py.File(series, "a", libver="latest")
            self._truncate(sim.t, sim.step_count)
            self._snapshots = self._drop_snapshots_after(sim.t)
        else:
            for old in d.glob("fields_*"):
                old.unlink()
            self._create_series(series, sim)
            (d / "case.toml").write_text(_toml(sim.case.to_dict()))
        self._series.swmr_mode = True

    def _create_series(self, path, sim) -> None:
        import h5py

        g = sim.grid
        tmp = path.with_name(path.name + ".tmp")
        f = h5py.File(tmp, "w", libver="latest")
        for key, value in sim.case.flat().items():
            f.attrs[key] = value
        f.attrs.update({"h0": sim.h0, "column_A": sim.column.A, "column_Jx": sim.column.Jx,
                        "ranks": sim.comm.size})
        fields = f.create_group("fields")
        fields.attrs["x"] = g.x[: g.nx + 1]
        fields.attrs["y"] = g.y[:: g.nx + 1]
        fields.attrs["layout"] = "[time, j, i] at (x[i], y[j])"
        fields.create_dataset("time", (0,), maxshape=(None,), dtype="f8", chunks=(256,))
        shape = (g.ny + 1, g.nx + 1)
        for name in ("h", "A", "Jx", "Jy"):
            fields.create_dataset(name, (0, *shape), maxshape=(None, *shape), dtype="f8",
                                  chunks=(1, *shape))
        steps = f.create_dataset("steps", (0, len(STEP_COLUMNS)),
                                 maxshape=(None, len(STEP_COLUMNS)), dtype="f8",
                                 chunks=(256, len(STEP_COLUMNS)))
        steps.attrs["columns"] = ",".join(STEP_COLUMNS)
        f.close()
        os.replace(tmp, path)
        self._series = h5py.File(path, "a", libver="latest")

    def _truncate(self, t: float, step: int) -> None:
        """On restart: drop the records after the checkpoint (a crashed run's tail)."""
        f = self._series
        fields = f["fields"]
        keep = int(np.count_nonzero(fields["time"][:] < t - 1e-12 * max(1.0, abs(t))))
        for name in ("time", "h", "A", "Jx", "Jy"):
            fields[name].resize(keep, axis=0)
        steps = f["steps"]
        keep = int(np.count_nonzero(steps[:, 0] <= step)) if steps.shape[0] else 0
        steps.resize(keep, axis=0)

    def _drop_snapshots_after(self, t: float) -> int:
        """On restart: remove the XDMF snapshots from the checkpoint's time on (a crashed
        run's tail; the continued run writes its own, starting with one at ``t``);
        returns the number of snapshots kept."""
        import re

        kept = 0
        for xdmf in sorted(self.directory.glob("fields_*.xdmf")):
            found = re.search(r'<Time Value="([^"]+)"', xdmf.read_text())
            if found is None or float(found.group(1)) >= t - 1e-12 * max(1.0, abs(t)):
                xdmf.unlink()
                xdmf.with_suffix(".h5").unlink(missing_ok=True)
            else:
                kept += 1
        return kept

    @staticmethod
    def _append(dataset, row) -> None:
        n = dataset.shape[0]
        dataset.resize(n + 1, axis=0)
        dataset[n] = row

    def _recorded(self, sim) -> bool:
        if sim.comm.rank != 0:
            return sim.comm.bcast(None, root=0)
        times = self._series["fields"]["time"]
        done = times.shape[0] > 0 and abs(times[-1] - sim.t) <= 1e-12 * max(1.0, sim.t)
        return sim.comm.bcast(done, root=0)

    def _write_series(self, sim) -> None:
        A = sim.grid.as_grid(sim.forms.amplitude())  # collective
        if sim.comm.rank != 0:
            return
        g, f = sim.grid, self._series["fields"]
        self._append(f["time"], sim.t)
        self._append(f["h"], g.as_grid(sim.surface.h))
        self._append(f["A"], A)
        self._append(f["Jx"], g.as_grid(sim.fluxes.Jx))
        self._append(f["Jy"], g.as_grid(sim.fluxes.Jy))
        self._series.flush()

    def write_fields(self, sim) -> None:
        """One XDMF snapshot of ρ, v, p, h (P1) on the current mesh (collective)."""
        comm = sim.comm
        name = f"fields_{self._snapshots:05d}"
        tmp_dir = self.directory / ".tmp"
        self._rho1.interpolate(sim.rho)
        self._v1.interpolate(sim.u)
        with XDMFFile(comm, str(tmp_dir / f"{name}.xdmf"), "w") as xdmf:
            xdmf.write_mesh(sim.chute.msh)
            for fun in (self._rho1, self._v1, sim.p, sim.h_fun):
                xdmf.write_function(fun, sim.t)
        comm.Barrier()
        if comm.rank == 0:
            os.replace(tmp_dir / f"{name}.h5", self.directory / f"{name}.h5")
            os.replace(tmp_dir / f"{name}.xdmf", self.directory / f"{name}.xdmf")
        comm.Barrier()
        self._snapshots += 1
        self._last_xdmf_time = sim.t

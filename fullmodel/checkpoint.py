"""Checkpoints of a full-model run: everything needed to continue it exactly, on any
number of ranks (``fullmodel.output`` says where the file lives and when it is written).

The file holds the surface h on the column grid, ρ at every P2 dof keyed by a
rank-independent integer (:func:`rho_dof_keys`: the dof's place in the flat slab), the
Adams–Bashforth history, the time, step and step sizes, and the case's parameters.  It
is written by rank 0 to a temporary name, flushed and renamed, so that a kill, a full
disk or an error during the write leaves the previous checkpoint as it was.
"""

from __future__ import annotations

import os

import h5py
import numpy as np

from common.logs import get_logger

from .batch import OutputError, fault_point, rank0_io

log = get_logger("fullmodel.simulation")  # the run's log lines keep their source name


def zeta_candidates(levels: np.ndarray) -> np.ndarray:
    """The ζ of the P2 dofs of a layered column: the layer levels and their midpoints."""
    return np.sort(np.concatenate([levels, (levels[1:] + levels[:-1]) / 2]))


def values_by_key(keys: np.ndarray, values: np.ndarray, wanted: np.ndarray, what: str
                  ) -> np.ndarray:
    """``values`` (sorted by ``keys``) at the keys ``wanted``; ValueError naming ``what``
    if any is missing."""
    where = np.clip(np.searchsorted(keys, wanted), 0, len(keys) - 1)
    if not np.array_equal(keys[where], wanted):
        raise ValueError(f"{what}: its ρ dofs do not match this case's mesh")
    return values[where]


def rho_dof_keys(Vrho, chute, h0: float) -> np.ndarray:
    """A rank-independent integer key of every local P2 dof of ρ, from its position
    in the flat slab: (2 nx x/Lx, 2 ny y/Ly, index of ζ among the layer levels and their
    midpoints).  Called while the mesh is flat (h = h0 everywhere)."""
    m, levels = chute, chute.levels
    xyz = Vrho.tabulate_dof_coordinates()
    a = np.rint(xyz[:, 0] * 2 * m.nx / m.Lx).astype(np.int64)
    b = np.rint(xyz[:, 1] * 2 * m.ny / m.Ly).astype(np.int64)
    candidates = zeta_candidates(levels)
    zeta = xyz[:, 2] / h0
    c = np.clip(np.searchsorted(candidates, zeta - 1e-9), 0, len(candidates) - 1)
    if np.max(np.abs(candidates[c] - zeta), initial=0.0) > 1e-8:
        raise RuntimeError("a P2 dof is at neither a layer level nor a midpoint")
    return (a * (2 * m.ny + 1) + b) * len(candidates) + c


def write_checkpoint(sim, path, extra: dict | None = None) -> None:
    """Everything needed to continue exactly (collective; written by rank 0 to a
    temporary name, flushed to disk, then renamed: a kill, a full disk or any error
    during the write leaves the previous checkpoint as it was).  ``extra``: more
    attributes (the output's due times).  Raises OutputError on every rank."""
    n_owned = sim.Vrho.dofmap.index_map.size_local
    keys = sim.comm.gather(sim.rho_keys[:n_owned], root=0)
    values = sim.comm.gather(sim.rho.x.array[:n_owned].copy(), root=0)

    def write():
        k, v = np.concatenate(keys), np.concatenate(values)
        order = np.argsort(k)
        tmp = str(path) + ".tmp"
        try:
            with h5py.File(tmp, "w") as f:
                f.attrs.update({"t": sim.t, "step": sim.step_count,
                                "dt_next": sim.dt_next, "last_dt": sim.last_dt,
                                "h0": sim.h0, "mass_error_max": sim.mass_error_max,
                                "ranks": sim.comm.size})
                for key, value in sim.case.flat().items():
                    f.attrs["case." + key] = value
                for key, value in (extra or {}).items():
                    f.attrs[key] = value
                f["h"] = sim.surface.h
                fault_point("checkpoint-write")
                f["rho_keys"], f["rho"] = k[order], v[order]
                if sim.ab2.previous is not None:
                    F, Q, dt = sim.ab2.previous
                    f["ab2_rate"] = F
                    f.attrs["ab2_flux"], f.attrs["ab2_dt"] = Q, dt
                f.attrs["complete"] = True
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise
        os.replace(tmp, path)

    previous = f"; the last good checkpoint is kept: {path}" if (
        sim.last_checkpoint_step is not None) else ""
    try:
        rank0_io(sim.comm, write, f"checkpoint {path}")
    except OutputError as exc:
        raise OutputError(f"{exc}{previous}") from None
    sim.last_checkpoint_step = sim.step_count


def read_checkpoint(sim, path) -> None:
    """Continue from a checkpoint (any number of ranks wrote it)."""
    with h5py.File(path, "r") as f:
        if abs(float(f.attrs["h0"]) - sim.h0) > 1e-12 * sim.h0:
            raise ValueError(f"{path}: written for h0 = {f.attrs['h0']}, this case has "
                             f"{sim.h0}")
        h = f["h"][:]
        keys, values = f["rho_keys"][:], f["rho"][:]
        t, step = float(f.attrs["t"]), int(f.attrs["step"])
        dt_next, last_dt = float(f.attrs["dt_next"]), float(f.attrs["last_dt"])
        ab2 = ((f["ab2_rate"][:], float(f.attrs["ab2_flux"]), float(f.attrs["ab2_dt"]))
               if "ab2_rate" in f else None)
        sim.mass_error_max = float(f.attrs["mass_error_max"])
        sim.restart_attrs = {k: f.attrs[k] for k in f.attrs if k.startswith("output.")}
    if h.shape != sim.surface.h.shape:
        raise ValueError(f"{path}: the column grid does not match this case's mesh")
    rho = values_by_key(keys, values, sim.rho_keys, str(path))
    sim.surface.h = h.copy()
    sim.move_mesh(h)
    sim.rho.x.array[:] = rho
    sim.rho.x.scatter_forward()
    sim.ab2.previous = ab2
    sim.t, sim.step_count, sim.dt_next, sim.last_dt = t, step, dt_next, last_dt
    sim.volume = sim.forms.volume()
    sim.flow_current = False
    sim.previous = None
    sim.last_checkpoint, sim.last_checkpoint_step = str(path), step
    log.info("restarted from %s at t = %.6g, step %d", path, t, step)

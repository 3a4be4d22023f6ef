"""Start a run from a checkpoint written on another mesh of the same chute.

A grown pattern costs hours to reach on a coarse mesh and several times more on a fine
one.  ``python -m fullmodel run CASE --start-from CKPT`` starts a new run from the state
of another run's checkpoint; when the two meshes differ (nx, ny, nz, grading or
diagonal, not the domain), :func:`read_checkpoint_onto` interpolates that state onto
this case's mesh:

- h: the P1 interpolant on the old base triangulation, at the new columns;
- ρ: the old P2 field at the new P2 dofs, in the flat reference slab (x, y, ζ = z/h),
  the coordinates both meshes share: the mesh of a chute is that slab with every
  column stretched to its h, so a point keeps its ζ when h changes.

Both are interpolations: an interpolated state is exact for what the old space holds
exactly (P1 in (x, y) for h; P2 in (x, y, ζ) for ρ) and second (h) and third (ρ) order
otherwise (``tests/test_remesh.py``).  Mass is not conserved by the transfer; the run's
mass balance starts from the new mesh's volume, and the change is logged.  The
Adams–Bashforth history belongs to the old grid and is dropped: the first step is
forward Euler.

The old mesh is rebuilt on every rank on its own (``MPI.COMM_SELF``, in the flat slab),
so each rank evaluates it at its own points: it is the old, coarser mesh.  The point
location uses dolfinx 0.5.2's ``geometry.BoundingBoxTree``, ``compute_collisions`` and
``compute_colliding_cells`` (listed in ``fullmodel/compat.py``).
"""

from __future__ import annotations

import h5py
import numpy as np
from dolfinx import fem
from dolfinx import geometry as dgeometry
from mpi4py import MPI

from common.logs import get_logger
from geometry import build_chute

from .checkpoint import read_checkpoint, rho_dof_keys, values_by_key, zeta_candidates
from .surface import ColumnGrid

log = get_logger("fullmodel.simulation")

# The mesh keys of a checkpoint that may differ between the old and the new mesh; the
# others (the domain and its boundaries) must agree.
MESH_KEYS = ("nx", "ny", "nz", "grading", "diagonal")
DOMAIN_KEYS = ("Lx", "Ly", "ends", "sides")


class RemeshError(ValueError):
    pass


def checkpoint_attrs(path) -> dict:
    """A checkpoint's attributes, as plain Python values."""
    with h5py.File(path, "r") as f:
        return {k: _plain(f.attrs[k]) for k in f.attrs}


def mesh_of(attrs: dict) -> dict:
    """The mesh table of the case that wrote a checkpoint (from its attributes)."""
    return {k[len("case.mesh."):]: v for k, v in attrs.items() if k.startswith("case.mesh.")}


def same_mesh(path, case) -> bool:
    """Whether the checkpoint was written on this case's mesh (a plain restart)."""
    old, new = mesh_of(checkpoint_attrs(path)), case.mesh.to_dict()
    return all(old.get(k) == new[k] for k in MESH_KEYS + DOMAIN_KEYS)


def _plain(value):
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.generic):
        return value.item()
    return value


def lattice_points(keys: np.ndarray, nx: int, ny: int, Lx: float, Ly: float,
                   levels: np.ndarray, h0: float) -> np.ndarray:
    """The flat-slab coordinates (x, y, ζ h0) of the P2 dofs with these keys
    (the inverse of :func:`fullmodel.checkpoint.rho_dof_keys`)."""
    candidates = zeta_candidates(levels)
    nc = len(candidates)
    ab, c = np.divmod(np.asarray(keys, dtype=np.int64), nc)
    a, b = np.divmod(ab, 2 * ny + 1)
    return np.column_stack([a * Lx / (2 * nx), b * Ly / (2 * ny), candidates[c] * h0])


def evaluate_at(function: fem.Function, points: np.ndarray) -> np.ndarray:
    """A scalar function at points of its (serial) mesh; raises if a point is outside."""
    msh = function.function_space.mesh
    tree = dgeometry.BoundingBoxTree(msh, msh.topology.dim)
    candidates = dgeometry.compute_collisions(tree, points)
    colliding = dgeometry.compute_colliding_cells(msh, candidates, points)
    # The first colliding cell of each point (-1: none).
    hit = np.diff(colliding.offsets) > 0
    cells = np.full(len(points), -1, dtype=np.int32)
    cells[hit] = colliding.array[colliding.offsets[:-1][hit]]
    if np.any(cells < 0):
        bad = points[np.argmax(cells < 0)]
        raise RemeshError(f"{np.count_nonzero(cells < 0)} points lie outside the old mesh "
                          f"(the first at {bad})")
    return function.eval(points, cells).reshape(-1)


def old_fields(path, mesh: dict, h0: float):
    """The checkpoint's h and ρ as functions on its own flat mesh (table ``mesh``),
    rebuilt on this rank: (h as a 3D P1 function constant along columns, ρ as a P2
    function, ∫ h dA)."""
    with h5py.File(path, "r") as f:
        h, keys, values = f["h"][:], f["rho_keys"][:], f["rho"][:]
    old = build_chute(mesh["Lx"], mesh["Ly"], h0, mesh["nx"], mesh["ny"], mesh["nz"],
                      grading=mesh["grading"], comm=MPI.COMM_SELF, diagonal=mesh["diagonal"])
    if h.shape != ((old.nx + 1) * (old.ny + 1),):
        raise RemeshError(f"{path}: h has {h.shape[0]} columns, its mesh "
                          f"{(old.nx + 1) * (old.ny + 1)}")
    V1 = fem.FunctionSpace(old.msh, ("Lagrange", 1))
    h_old = fem.Function(V1)
    h_old.x.array[:] = h[old.column[old.node_of_p1_dof(V1)]]
    V2 = fem.FunctionSpace(old.msh, ("Lagrange", 2))
    rho_old = fem.Function(V2)
    try:
        rho_old.x.array[:] = values_by_key(keys, values, rho_dof_keys(V2, old, h0),
                                           f"{path} (its own mesh table)")
    except ValueError as exc:
        raise RemeshError(str(exc)) from None
    return h_old, rho_old, float(ColumnGrid(old).mass @ h)


def read_checkpoint_onto(sim, path) -> dict:
    """Set the simulation's state (h, ρ, time, step size) from a checkpoint written on
    another mesh of the same chute, interpolated; returns what the transfer did."""
    case_mesh = sim.case.mesh.to_dict()
    attrs = checkpoint_attrs(path)
    mesh = mesh_of(attrs)
    for k in DOMAIN_KEYS:
        if mesh.get(k) != case_mesh[k]:
            raise RemeshError(f"{path}: written for mesh.{k} = {mesh.get(k)!r}, this case "
                              f"has {case_mesh[k]!r} (only {', '.join(MESH_KEYS)} may "
                              f"differ)")
    h0_old = float(attrs["h0"])
    if abs(h0_old - sim.h0) > 1e-12 * sim.h0:
        raise RemeshError(f"{path}: written for h0 = {h0_old}, this case has {sim.h0}")
    h_old, rho_old, mass_old = old_fields(path, mesh, sim.h0)

    grid, chute = sim.grid, sim.chute
    columns = np.column_stack([grid.x, grid.y, np.full(grid.ncol, 0.5 * sim.h0)])
    # Rank 0 evaluates h (replicated on the column grid), every rank its own ρ dofs.
    h = evaluate_at(h_old, columns) if sim.comm.rank == 0 else None
    h = sim.comm.bcast(h, root=0)
    h[sim.surface.fixed] = sim.h0  # the inlet columns stay the inflow state
    h = grid.expand(h)  # periodic images take their sources' values
    points = lattice_points(sim.rho_keys, chute.nx, chute.ny, chute.Lx, chute.Ly,
                            chute.levels, sim.h0)
    rho = evaluate_at(rho_old, points)

    sim.surface.h = h.copy()
    sim.move_mesh(h)
    sim.rho.x.array[:] = rho
    sim.rho.x.scatter_forward()
    sim.ab2.previous = None
    sim.t, sim.step_count = float(attrs["t"]), int(attrs["step"])
    sim.dt_next, sim.last_dt = float(attrs["dt_next"]), float(attrs["last_dt"])
    sim.volume = sim.forms.volume()
    sim.flow_current = False
    sim.previous = None
    sim.mass_error_max = 0.0
    sim.restart_attrs = {}
    mass_new = grid.integral(h)
    rho_min = sim.comm.allreduce(float(rho.min(initial=np.inf)), op=MPI.MIN)
    rho_max = sim.comm.allreduce(float(rho.max(initial=-np.inf)), op=MPI.MAX)
    report = {"from": str(path), "t": sim.t, "step": sim.step_count,
              "old_mesh": {k: mesh[k] for k in MESH_KEYS},
              "new_mesh": {k: case_mesh[k] for k in MESH_KEYS},
              "mass_old": mass_old, "mass_new": mass_new,
              "mass_change_relative": (mass_new - mass_old) / mass_old,
              "h_min_old": float(h_old.x.array.min()), "h_min_new": float(h.min()),
              "rho_range_new": [rho_min, rho_max]}
    log.info("started from %s at t = %.6g, step %d, interpolated from %s onto %s: "
             "∫h changed by %.2e relative, h_min %.4g -> %.4g",
             path, sim.t, sim.step_count, report["old_mesh"], report["new_mesh"],
             report["mass_change_relative"], report["h_min_old"], report["h_min_new"])
    return report



def start_from_checkpoint(sim, path) -> dict:
    """A new run's state from another run's checkpoint: read as it is when it was written
    on this case's mesh (the Adams–Bashforth history kept), interpolated otherwise
    (:func:`read_checkpoint_onto`).  The new run's checkpoints and mass balance are its
    own.  Returns what was done (the run's summary keeps it as ``started_from``)."""
    if same_mesh(path, sim.case):
        read_checkpoint(sim, path)
        report = {"from": str(path), "t": sim.t, "step": sim.step_count,
                  "interpolated": False}
    else:
        report = read_checkpoint_onto(sim, path) | {"interpolated": True}
    sim.restart_attrs = {}
    sim.last_checkpoint, sim.last_checkpoint_step = None, None
    sim.started_from = report
    return report

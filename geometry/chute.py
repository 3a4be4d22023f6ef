"""The layered chute mesh of the full model.

The domain is the chute ``0 < x < Lx, 0 < y < Ly, 0 < z < h(x, y)``.  It is built as
a flat unit slab ``0 < ζ < 1`` in gmsh — a structured (transfinite) triangulation of
the rectangle, extruded in ``nz`` layers, each prism split into three tetrahedra —
and then stretched column by column,

    z = ζ h(x, y),   0 ≤ ζ ≤ 1,

so that every vertex keeps the ``(x, y)`` of its column and its layer coordinate
``ζ``.  The layers may be graded toward the bottom, where the order parameter and the
shear have their boundary layer: layer thicknesses form a geometric progression
whose top-to-bottom ratio is ``grading``.

Every tetrahedron of a split prism has one vertical edge, so its volume is
``(ζ_{k+1} - ζ_k) h(column of that edge) × (its triangle's area) / 3``: for a
column-wise surface ``h > 0`` no cell can invert or collapse, and the mesh volume is
exactly the integral of the piecewise-linear interpolant of ``h`` over the
triangulation.

The mesh is built on rank 0 of ``comm`` and distributed by dolfinx.  The dolfinx
0.5.2–specific calls of the package are ``dolfinx.io.gmshio.model_to_mesh(model, comm,
rank, gdim)`` (here) and the geometry accessors in :mod:`geometry.motion`
(``_coordinates``, ``_cell_nodes``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import time
from collections.abc import Callable
from typing import ClassVar

import numpy as np
import ufl
from dolfinx import mesh as dmesh
from mpi4py import MPI

from thinlayer.logs import get_logger

log = get_logger(__name__)

Surface = Callable[[np.ndarray, np.ndarray], np.ndarray] | float | np.ndarray

_DIAGONALS = {"left": "Left", "right": "Right", "alternating": "AlternateRight",
              "alternating-left": "AlternateLeft"}


class Tags:
    """Physical-group numbers: facet tags for the six boundaries, the cell tag."""

    BOTTOM = 1  # z = 0, the rough plane
    SURFACE = 2  # z = h(x, y), the free surface
    INLET = 3  # x = 0
    OUTLET = 4  # x = Lx
    SIDE_Y0 = 5  # y = 0
    SIDE_Y1 = 6  # y = Ly
    VOLUME = 7  # cell tag of the granular layer

    FACETS: ClassVar[dict[str, int]] = {
        "bottom": BOTTOM, "surface": SURFACE, "inlet": INLET, "outlet": OUTLET,
        "side_y0": SIDE_Y0, "side_y1": SIDE_Y1}


def layer_levels(nz: int, grading: float = 1.0) -> np.ndarray:
    """The ζ of the ``nz + 1`` layer interfaces, ``ζ_0 = 0 < ζ_1 < … < ζ_nz = 1``.

    Thicknesses ``t_k = t_0 r^k`` with ``r = grading^(1/(nz-1))``, so that
    ``t_{nz-1} / t_0 = grading`` (``grading > 1``: thinnest layer at the bottom).
    """
    if nz < 1:
        raise ValueError(f"nz must be ≥ 1, got {nz}")
    if not (np.isfinite(grading) and grading > 0):
        raise ValueError(f"grading must be a positive number, got {grading}")
    if nz == 1 or grading == 1.0:
        levels = np.arange(nz + 1) / nz
    else:
        r = grading ** (1.0 / (nz - 1))
        thickness = r ** np.arange(nz)
        levels = np.concatenate([[0.0], np.cumsum(thickness) / thickness.sum()])
    levels[0], levels[-1] = 0.0, 1.0
    return levels


@dataclasses.dataclass
class Chute:
    """A layered chute mesh and what is needed to stretch its columns.

    Per-node arrays are indexed like ``msh.geometry.x`` (the local geometry nodes,
    owned and ghost), which is *not* the order of P1 degrees of freedom; see
    :meth:`node_of_p1_dof`.  A P1 function on the 3D mesh that is constant along
    columns represents ``h(x, y)``: ``u.x.array[:] = chute.surface_height_at_nodes()
    [chute.node_of_p1_dof(V)]``.
    """

    Tags: ClassVar[type[Tags]] = Tags

    msh: dmesh.Mesh
    cell_tags: dmesh.MeshTags
    facet_tags: dmesh.MeshTags
    Lx: float
    Ly: float
    nx: int
    ny: int
    nz: int
    grading: float
    diagonal: str
    levels: np.ndarray  # ζ of the nz + 1 layer interfaces
    layer: np.ndarray  # layer-interface index k of every local node (ζ = levels[k])
    column: np.ndarray  # column index i + (nx + 1) j of every local node
    zeta: np.ndarray  # ζ of every local node, exact (levels[layer])
    slab_volume: np.ndarray  # signed volume of every local cell in the flat unit slab
    h_nodes: np.ndarray = dataclasses.field(repr=False, default=None)  # current h at nodes

    @property
    def comm(self) -> MPI.Comm:
        return self.msh.comm

    def surface_height_at_nodes(self) -> np.ndarray:
        """``h(x, y)`` of the current surface at every local geometry node (a copy)."""
        return self.h_nodes.copy()

    def column_of(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Column index ``i + (nx + 1) j`` of points lying on the grid's columns."""
        i = np.rint(np.asarray(x) * (self.nx / self.Lx)).astype(np.int64)
        j = np.rint(np.asarray(y) * (self.ny / self.Ly)).astype(np.int64)
        return i + (self.nx + 1) * j

    def node_of_p1_dof(self, V) -> np.ndarray:
        """For a scalar P1 space ``V`` on ``msh``: the geometry node of every local dof.

        ``u.x.array[:] = values_at_nodes[chute.node_of_p1_dof(V)]`` copies a per-node
        array into a P1 function (P1 dofs and P1 geometry nodes share the cell-local
        ordering).
        """
        from geometry.motion import _cell_nodes

        cell_dofs = V.dofmap.list.array.reshape(-1, 4)
        cells = _cell_nodes(self.msh)
        n_dofs = V.dofmap.index_map.size_local + V.dofmap.index_map.num_ghosts
        node = np.full(n_dofs, -1, dtype=np.int64)
        node[cell_dofs.ravel()] = cells[: cell_dofs.shape[0]].ravel()
        if np.any(node < 0):
            raise RuntimeError("some P1 dofs belong to no local cell")
        return node

    def dx(self) -> ufl.Measure:
        return ufl.Measure("dx", domain=self.msh, subdomain_data=self.cell_tags)

    def ds(self) -> ufl.Measure:
        """Exterior-facet measure; ``chute.ds()(Tags.SURFACE)`` is the free surface."""
        return ufl.Measure("ds", domain=self.msh, subdomain_data=self.facet_tags)

    def counts(self) -> dict[str, int]:
        """Global numbers of cells, vertices and tagged facets per boundary."""
        tdim = self.msh.topology.dim
        out = {"cells": self.msh.topology.index_map(tdim).size_global,
               "vertices": self.msh.topology.index_map(0).size_global}
        n_owned = self.msh.topology.index_map(tdim - 1).size_local
        owned = self.facet_tags.indices < n_owned
        for name, tag in Tags.FACETS.items():
            local = int(np.count_nonzero(self.facet_tags.values[owned] == tag))
            out[f"facets_{name}"] = self.comm.allreduce(local, op=MPI.SUM)
        return out


@contextlib.contextmanager
def _gmsh_session():
    """Initialize gmsh unless the caller already has; finalize only what we initialized."""
    import gmsh

    # gmsh 4.8 has no isInitialized(); model.list() prints an error if it is not.
    devnull = os.open(os.devnull, os.O_WRONLY)
    saved = os.dup(2)
    try:
        os.dup2(devnull, 2)
        try:
            initialized = len(gmsh.model.list()) > 0
        except Exception:
            initialized = False
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)
    if not initialized:
        gmsh.initialize(readConfigFiles=False)
    terminal = gmsh.option.getNumber("General.Terminal")
    gmsh.option.setNumber("General.Terminal", 0)
    try:
        yield gmsh
    finally:
        if initialized:
            gmsh.option.setNumber("General.Terminal", terminal)
        else:
            gmsh.finalize()


def _gmsh_slab(gmsh, Lx, Ly, nx, ny, levels, arrangement):
    """Mesh the unit slab [0, Lx] × [0, Ly] × [0, 1] in the current gmsh model."""
    geo = gmsh.model.geo
    corners = [geo.addPoint(0, 0, 0), geo.addPoint(Lx, 0, 0), geo.addPoint(Lx, Ly, 0),
               geo.addPoint(0, Ly, 0)]
    lines = [geo.addLine(corners[k], corners[(k + 1) % 4]) for k in range(4)]
    base = geo.addPlaneSurface([geo.addCurveLoop(lines)])
    for line, n in zip(lines, (nx, ny, nx, ny), strict=True):
        geo.mesh.setTransfiniteCurve(line, n + 1)
    geo.mesh.setTransfiniteSurface(base, arrangement)
    nz = len(levels) - 1
    out = geo.extrude([(2, base)], 0, 0, 1, numElements=[1] * nz,
                      heights=[float(z) for z in levels[1:]], recombine=False)
    geo.synchronize()
    top, volume = out[0][1], out[1][1]
    assert out[1][0] == 3
    model = gmsh.model
    model.addPhysicalGroup(3, [volume], Tags.VOLUME)
    model.addPhysicalGroup(2, [base], Tags.BOTTOM)
    model.addPhysicalGroup(2, [top], Tags.SURFACE)
    # Identify the lateral faces by their bounding boxes, not by extrude's output order.
    tol = 1e-9 * max(Lx, Ly)
    lateral: dict[int, list[int]] = {}
    for dim, tag in out[2:]:
        x0, y0, _, x1, y1, _ = model.getBoundingBox(dim, tag)
        if abs(x1 - x0) < tol:
            side = Tags.INLET if abs(x0) < tol else Tags.OUTLET
        elif abs(y1 - y0) < tol:
            side = Tags.SIDE_Y0 if abs(y0) < tol else Tags.SIDE_Y1
        else:
            raise RuntimeError(f"lateral surface {tag} is not a chute side")
        lateral.setdefault(side, []).append(tag)
    for side in (Tags.INLET, Tags.OUTLET, Tags.SIDE_Y0, Tags.SIDE_Y1):
        model.addPhysicalGroup(2, lateral[side], side)
    model.mesh.generate(3)


def _snap(values: np.ndarray, length: float, n: int, what: str) -> tuple[np.ndarray, np.ndarray]:
    """Snap coordinates to the grid ``length * i / n`` (gmsh's are off by rounding)."""
    index = np.rint(values * (n / length)).astype(np.int64)
    snapped = length * index / n
    if values.size and np.max(np.abs(values - snapped)) > 1e-8 * length:
        raise RuntimeError(f"mesh nodes are not on the {what} grid")
    return snapped, index


def build_chute(Lx: float, Ly: float, surface: Surface, nx: int, ny: int, nz: int,
                grading: float = 1.0, comm: MPI.Comm = MPI.COMM_WORLD,
                diagonal: str = "alternating") -> Chute:
    """Build the layered chute ``0 < z < h(x, y)`` on rank 0 and distribute it.

    ``surface`` is a vectorized ``h(x, y) -> array`` or a number (a flat layer).
    ``nx × ny`` rectangles, each cut into two triangles along a diagonal chosen by
    ``diagonal`` ('left', 'right', 'alternating', 'alternating-left'), extruded in
    ``nz`` layers: ``6 nx ny nz`` tetrahedra, ``(nx+1)(ny+1)(nz+1)`` vertices.
    Raises :class:`geometry.motion.MeshMotionError` if ``surface`` is not admissible.
    """
    from geometry.motion import _cell_nodes, _coordinates, move_to_surface, signed_volumes

    if diagonal not in _DIAGONALS:
        raise ValueError(f"diagonal must be one of {sorted(_DIAGONALS)}, got {diagonal!r}")
    for name, n in (("nx", nx), ("ny", ny), ("nz", nz)):
        if int(n) != n or n < 1:
            raise ValueError(f"{name} must be a positive integer, got {n}")
    if not (Lx > 0 and Ly > 0):
        raise ValueError(f"Lx and Ly must be positive, got {Lx}, {Ly}")
    Lx, Ly, nx, ny, nz = float(Lx), float(Ly), int(nx), int(ny), int(nz)
    levels = layer_levels(nz, grading)

    from dolfinx.io import gmshio

    t0 = time.perf_counter()
    if comm.rank == 0:
        with _gmsh_session() as gmsh:
            previous = gmsh.model.getCurrent() if gmsh.model.list() else None
            gmsh.model.add("chute")
            gmsh.model.setCurrent("chute")
            try:
                _gmsh_slab(gmsh, Lx, Ly, nx, ny, levels, _DIAGONALS[diagonal])
                t_gmsh = time.perf_counter() - t0
                msh, cell_tags, facet_tags = gmshio.model_to_mesh(gmsh.model, comm, 0, gdim=3)
            finally:
                gmsh.model.remove()
                if previous is not None and previous in gmsh.model.list():
                    gmsh.model.setCurrent(previous)
    else:
        t_gmsh = 0.0
        msh, cell_tags, facet_tags = gmshio.model_to_mesh(None, comm, 0, gdim=3)
    t_dolfinx = time.perf_counter() - t0 - t_gmsh

    # Exact column coordinates and layer levels: snap gmsh's rounded ones.
    x = _coordinates(msh)
    x[:, 0], i = _snap(x[:, 0], Lx, nx, "x")
    x[:, 1], j = _snap(x[:, 1], Ly, ny, "y")
    layer = np.abs(x[:, 2][:, None] - levels[None, :]).argmin(axis=1)
    if x.shape[0] and np.max(np.abs(x[:, 2] - levels[layer])) > 1e-8:
        raise RuntimeError("mesh nodes are not on the layer interfaces")
    zeta = levels[layer]
    x[:, 2] = zeta
    slab_volume = signed_volumes(x, _cell_nodes(msh))
    if slab_volume.size and np.min(np.abs(slab_volume)) <= 0.0:
        raise RuntimeError("the flat slab has degenerate cells")

    chute = Chute(msh=msh, cell_tags=cell_tags, facet_tags=facet_tags, Lx=Lx, Ly=Ly, nx=nx,
                  ny=ny, nz=nz, grading=float(grading), diagonal=diagonal, levels=levels,
                  layer=layer, column=i + (nx + 1) * j, zeta=zeta, slab_volume=slab_volume,
                  h_nodes=np.ones_like(zeta))
    move_to_surface(chute, surface)
    log.info("chute %g×%g, %d×%d×%d (grading %g): %d cells; gmsh %.2fs, dolfinx %.2fs",
             Lx, Ly, nx, ny, nz, grading, msh.topology.index_map(3).size_global, t_gmsh,
             t_dolfinx)
    return chute

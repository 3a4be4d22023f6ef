"""The layered chute mesh of the full model.

The domain is the chute ``0 < x < Lx, 0 < y < Ly, 0 < z < h(x, y)``.  It is built as
a flat unit slab ``0 < ζ < 1`` — a structured grid of the rectangle extruded in ``nz``
layers, as hexahedra or with each prism over a triangle split into three tetrahedra —
loaded into gmsh as discrete entities with physical groups, converted by dolfinx, and
then stretched column by column,

    z = ζ h(x, y),   0 ≤ ζ ≤ 1,

so that every vertex keeps the ``(x, y)`` of its column and its layer coordinate
``ζ``.  The layers may be graded toward the bottom, where the order parameter and the
shear have their boundary layer: layer thicknesses form a geometric progression
whose top-to-bottom ratio is ``grading``.

Every tetrahedron of a split prism has one vertical edge, so its volume is
``(ζ_{k+1} - ζ_k) h(column of that edge) × (its triangle's area) / 3``: for a
column-wise surface ``h > 0`` no cell can invert, and the mesh volume is exactly the
integral of the piecewise-linear interpolant of ``h`` over the triangulation (for
hexahedra, the same holds corner by corner, with the bilinear interpolant).

Tetrahedra or hexahedra: a split prism is not a tensor product, so on tetrahedra a
problem whose data depend on z only (a uniform flowing layer) has a discrete solution
that varies from column to column by the discretization error (-Δu = 1 + cos 3z on a
5×3×4 chute: 9% of max u with P1, 1% with P2).  On hexahedra it is column-independent
to rounding, for Q1 and Q2 (``tests/test_geometry.py``).

The slab is not meshed by gmsh's own extrusion: gmsh 4.8 splits the extruded prisms
conformingly but cuts the faces on ``y = 0`` and ``y = Ly`` along different diagonals
(and those on ``x = 0`` and ``x = Lx``), so opposite sides would not match, as periodic
conditions on P2 need.  Here the split follows the column numbering (see
:func:`_structured_slab`) and opposite sides are translates of each other.

The mesh is built on rank 0 of ``comm`` and distributed by dolfinx, which partitions it
with PT-Scotch.  Debian 12's PT-Scotch 7 partitions with several threads and then
differently on every call (on 2 ranks: 23394/22956 cells, then 22956/23736, then
23736/22898 for one chute in one process), and with the partition the dof numbering,
the order of every parallel sum and MUMPS's ordering change: two runs of one case on
2 ranks agreed only to round-off, and MUMPS's flop count for one matrix varied by 10 %.
Importing this module sets ``SCOTCH_PTHREAD_NUMBER = 1`` (unless the environment
already sets it): one thread, the same partition on every call and every run.
``partition="columns"`` replaces the graph partition by blocks of whole columns
(:func:`column_blocks`), for the column multigrid of the Stokes solver.  The dolfinx
0.5.2–specific calls of the package are ``dolfinx.io.gmshio.model_to_mesh(model, comm,
rank, gdim)`` with its module's ``create_mesh`` patched to pass a cell partitioner
(:func:`_partitioned_by`; the partitioner's signature and ``AdjacencyList_int32``),
``msh.geometry.input_global_indices`` and ``V.dofmap.list.array``
(here), and the geometry accessors ``_coordinates`` and ``_cell_nodes`` in
:mod:`geometry.cells`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import signal
import threading
import time
from typing import ClassVar

import numpy as np
import ufl
from dolfinx import mesh as dmesh
from mpi4py import MPI

from common.logs import get_logger
from geometry.cells import _cell_nodes, _coordinates, corner_jacobians, signed_volumes
from geometry.motion import Surface, move_to_surface

log = get_logger(__name__)

# One PT-Scotch thread: a repeatable mesh partition (see the module docstring).  Read by
# libscotch when it partitions, so setting it here, before any mesh exists, suffices.
os.environ.setdefault("SCOTCH_PTHREAD_NUMBER", "1")

_DIAGONALS = ("alternating", "alternating-left", "left", "right")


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
    cell: str  # 'tetrahedron' or 'hexahedron'
    slab_jacobians: np.ndarray  # corner Jacobians of every local cell in the flat unit slab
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
        """For a scalar P1 (Q1) space ``V`` on ``msh``: the geometry node of every local dof.

        ``u.x.array[:] = values_at_nodes[chute.node_of_p1_dof(V)]`` copies a per-node
        array into a P1 function (P1 dofs and P1 geometry nodes share the cell-local
        ordering).
        """
        cells = _cell_nodes(self.msh)
        if (V.mesh is not self.msh or V.dofmap.dof_layout.num_dofs != cells.shape[1]
                or V.dofmap.bs != 1):
            raise ValueError("node_of_p1_dof needs a scalar P1 (Q1) space on the chute's mesh")
        cell_dofs = V.dofmap.list.array.reshape(-1, cells.shape[1])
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

    def facets(self, *tags: int) -> np.ndarray:
        """Local indices of the facets carrying any of ``tags`` (e.g. ``Tags.BOTTOM``)."""
        t = self.facet_tags
        return np.concatenate([t.indices[t.values == tag] for tag in tags])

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


def _import_gmshio():
    """``dolfinx.io.gmshio``, keeping Python's Ctrl-C handler.

    Importing gmsh 4.8's Python module sets SIGINT to SIG_DFL (Ctrl-C kills without a
    KeyboardInterrupt), and gmshio imports it on every rank.
    """
    handler = signal.getsignal(signal.SIGINT)
    from dolfinx.io import gmshio

    if handler is not None and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, handler)
    return gmshio


@contextlib.contextmanager
def _gmsh_session():
    """Initialize gmsh unless the caller already has; finalize only what we initialized."""
    import gmsh  # slow to import: only when a mesh is generated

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


def _structured_slab(Lx, Ly, nx, ny, levels, diagonal, cell):
    """Nodes, cells and tagged boundary facets of the unit slab (numpy, 0-based, gmsh order).

    Node ``(nz + 1) column + k``, column ``i + (nx+1) j``, sits at
    ``(Lx i/nx, Ly j/ny, ζ_k)``.  Hexahedra are the extruded rectangles.  For
    tetrahedra each rectangle is cut along a diagonal and each prism over a triangle with
    columns ``p < q < r`` split into ``(p_k, q_k, r_k, r_k+1)``, ``(p_k, q_k, q_k+1,
    r_k+1)``, ``(p_k, p_k+1, q_k+1, r_k+1)``: the vertical face over columns ``s < t`` is
    cut along ``s_k - t_k+1`` from either side (conforming), and the same way on ``y = 0``
    and ``y = Ly`` (and on ``x = 0`` and ``x = Lx``), so opposite sides match.
    """
    nz = len(levels) - 1
    ncol = (nx + 1) * (ny + 1)
    i, j = (a.ravel() for a in np.meshgrid(np.arange(nx + 1), np.arange(ny + 1), indexing="xy"))
    points = np.column_stack([np.repeat(Lx * i / nx, nz + 1), np.repeat(Ly * j / ny, nz + 1),
                              np.tile(levels, ncol)])
    ii, jj = (a.ravel() for a in np.meshgrid(np.arange(nx), np.arange(ny), indexing="xy"))
    c00, c10 = ii + (nx + 1) * jj, ii + 1 + (nx + 1) * jj
    c01, c11 = c00 + nx + 1, c10 + nx + 1
    below = np.arange(nz)[None, :]
    above = below + 1

    def stack(*corners, width):  # cells column by column, layer by layer in a column
        return np.stack(corners, axis=-1).reshape(-1, width)

    if cell == "hexahedron":
        base = np.column_stack([c00, c10, c11, c01])
        a, b, c, d = ((nz + 1) * v[:, None] for v in base.T)
        cells = stack(a + below, b + below, c + below, d + below,
                      a + above, b + above, c + above, d + above, width=8)
    else:
        # Base triangulation: each rectangle cut along its rising or its falling diagonal.
        rising = {"right": np.ones(ii.size, bool), "left": np.zeros(ii.size, bool),
                  "alternating": (ii + jj) % 2 == 0,
                  "alternating-left": (ii + jj) % 2 == 1}[diagonal][:, None]
        base = np.stack([
            np.where(rising, np.column_stack([c00, c10, c11]), np.column_stack([c00, c10, c01])),
            np.where(rising, np.column_stack([c00, c11, c01]), np.column_stack([c10, c11, c01]))],
            axis=1).reshape(-1, 3)
        p, q, r = ((nz + 1) * v[:, None] for v in np.sort(base, axis=1).T)
        cells = np.stack([  # prism by prism
            np.stack([p + below, q + below, r + below, r + above], axis=-1),
            np.stack([p + below, q + below, q + above, r + above], axis=-1),
            np.stack([p + below, p + above, q + above, r + above], axis=-1)],
            axis=2).reshape(-1, 4)
        negative = signed_volumes(points, cells) < 0  # orient every cell positively
        cells[negative, 2], cells[negative, 3] = cells[negative, 3], cells[negative, 2].copy()

    def lateral(s, t):
        """Facets of the vertical faces over the boundary edges ``s < t``."""
        s, t = ((nz + 1) * v[:, None] for v in (np.minimum(s, t), np.maximum(s, t)))
        if cell == "hexahedron":
            return stack(s + below, t + below, t + above, s + above, width=4)
        return np.stack([np.stack([s + below, t + below, t + above], axis=-1),
                         np.stack([s + below, t + above, s + above], axis=-1)],
                        axis=2).reshape(-1, 3)

    col = np.arange(ncol).reshape(ny + 1, nx + 1)  # col[j, i]
    facets = {Tags.BOTTOM: (nz + 1) * base, Tags.SURFACE: (nz + 1) * base + nz,
              Tags.INLET: lateral(col[:-1, 0], col[1:, 0]),
              Tags.OUTLET: lateral(col[:-1, nx], col[1:, nx]),
              Tags.SIDE_Y0: lateral(col[0, :-1], col[0, 1:]),
              Tags.SIDE_Y1: lateral(col[ny, :-1], col[ny, 1:])}
    return points, cells, facets


_GMSH_TYPES = {4: 4, 8: 5, 3: 2}  # nodes per element -> gmsh type (tet, hex, triangle)


def _gmsh_model(gmsh, points, cells, facets):
    """Load the slab into the current gmsh model as discrete entities with physical groups."""
    model = gmsh.model
    model.addDiscreteEntity(3, 1)
    model.mesh.addNodes(3, 1, np.arange(1, len(points) + 1), points.ravel())
    model.mesh.addElementsByType(1, _GMSH_TYPES[cells.shape[1]], np.arange(1, len(cells) + 1),
                                 cells.ravel() + 1)
    model.addPhysicalGroup(3, [1], Tags.VOLUME)
    first = len(cells) + 1
    for tag, elements in facets.items():
        model.addDiscreteEntity(2, tag)
        facet_type = 3 if elements.shape[1] == 4 else 2  # quadrangle or triangle
        model.mesh.addElementsByType(tag, facet_type, np.arange(first, first + len(elements)),
                                     elements.ravel() + 1)
        model.addPhysicalGroup(2, [tag], tag)
        first += len(elements)


PARTITIONS = ("graph", "columns")

# A cell's facets as positions in dolfinx's vertex order (the partitioner sees the cells
# after gmshio's permutation to it).
_CELL_FACETS = {
    4: np.array([[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]]),
    8: np.array([[0, 1, 2, 3], [0, 1, 4, 5], [0, 2, 4, 6], [1, 3, 5, 7], [2, 3, 6, 7],
                 [4, 5, 6, 7]]),
}


def column_blocks(nx: int, ny: int, parts: int) -> np.ndarray:
    """The rank of every rectangle ``(i, j)`` of the ``nx × ny`` grid, shape ``(nx, ny)``:
    recursive bisection of the grid, always across its longer side, each half's share of
    rectangles in proportion to its share of the ranks.  Raises ValueError if a rank
    would get no rectangle."""
    owner = np.full((nx, ny), -1, dtype=np.int32)

    def split(i0, i1, j0, j1, r0, r1):
        n = r1 - r0
        if n == 1:
            owner[i0:i1, j0:j1] = r0
            return
        half = n // 2
        if i1 - i0 >= j1 - j0:
            cut = min(max(i0 + round((i1 - i0) * half / n), i0 + 1), i1 - 1)
            split(i0, cut, j0, j1, r0, r0 + half)
            split(cut, i1, j0, j1, r0 + half, r1)
        else:
            cut = min(max(j0 + round((j1 - j0) * half / n), j0 + 1), j1 - 1)
            split(i0, i1, j0, cut, r0, r0 + half)
            split(i0, i1, cut, j1, r0 + half, r1)

    if nx * ny < parts:
        raise ValueError(f"a column partition of {nx}×{ny} rectangles over {parts} ranks "
                         "leaves ranks without cells")
    split(0, nx, 0, ny, 0, parts)
    counts = np.bincount(owner.ravel(), minlength=parts)
    if owner.min() < 0 or counts.min() == 0:
        raise ValueError(f"a column partition of {nx}×{ny} rectangles over {parts} ranks "
                         "leaves ranks without cells")
    return owner


def _column_partitioner(nx: int, ny: int, nz: int):
    """A dolfinx cell partitioner that keeps every column on one rank: each cell goes to
    the rank of its rectangle (:func:`column_blocks`), found from its vertices' input
    indices (column ``i + (nx + 1) j`` times ``nz + 1`` plus the layer), and is ghosted
    on the ranks of the cells it shares a facet with (as dolfinx's own partitioner does
    for ``GhostMode.shared_facet``)."""
    from dolfinx.cpp.graph import AdjacencyList_int32

    def partition(comm, parts, tdim, cells, ghost_mode):
        nodes = np.asarray(cells.array, dtype=np.int64)
        count = cells.num_nodes
        nodes = nodes.reshape(count, -1) if count else nodes.reshape(0, 4)
        column = nodes // (nz + 1)
        i = (column % (nx + 1)).min(axis=1, initial=nx)
        j = (column // (nx + 1)).min(axis=1, initial=ny)
        owner = column_blocks(nx, ny, parts)[np.minimum(i, nx - 1), np.minimum(j, ny - 1)]
        if ghost_mode == dmesh.GhostMode.none or count == 0:
            return AdjacencyList_int32(owner.astype(np.int32),
                                       np.arange(count + 1, dtype=np.int32))
        facets = _CELL_FACETS[nodes.shape[1]]
        keys = np.sort(nodes[:, facets], axis=2).reshape(count * len(facets), -1)
        cell_of = np.repeat(np.arange(count), len(facets))
        order = np.lexsort(keys.T[::-1])
        keys, cell_of = keys[order], cell_of[order]
        shared = np.all(keys[1:] == keys[:-1], axis=1)
        a, b = cell_of[:-1][shared], cell_of[1:][shared]
        cross = owner[a] != owner[b]
        ghost_cell = np.concatenate([a[cross], b[cross]])
        ghost_rank = np.concatenate([owner[b[cross]], owner[a[cross]]])
        # Per cell: its owner first, then each ghosting rank once.
        pairs = np.unique(np.stack([ghost_cell, ghost_rank], axis=1), axis=0)
        cell_all = np.concatenate([np.arange(count), pairs[:, 0]])
        rank_all = np.concatenate([owner, pairs[:, 1]])
        first = np.concatenate([np.zeros(count, bool), np.ones(len(pairs), bool)])
        order = np.lexsort((first, cell_all))
        offsets = np.zeros(count + 1, dtype=np.int32)
        np.cumsum(np.bincount(cell_all, minlength=count), out=offsets[1:])
        return AdjacencyList_int32(rank_all[order].astype(np.int32), offsets)

    return partition


@contextlib.contextmanager
def _partitioned_by(gmshio, partitioner):
    """gmshio.model_to_mesh with a cell partitioner: dolfinx 0.5.2's takes none, and
    calls the module's ``create_mesh``, which does (the one version-specific patch)."""
    if partitioner is None:
        yield
        return
    create_mesh = gmshio.create_mesh

    def create_mesh_partitioned(comm, cells, x, domain):
        return create_mesh(comm, cells, x, domain, partitioner=partitioner)

    gmshio.create_mesh = create_mesh_partitioned
    try:
        yield
    finally:
        gmshio.create_mesh = create_mesh


def build_chute(Lx: float, Ly: float, surface: Surface, nx: int, ny: int, nz: int,
                grading: float = 1.0, comm: MPI.Comm = MPI.COMM_WORLD,
                diagonal: str = "alternating", cell: str = "tetrahedron",
                partition: str = "graph") -> Chute:
    """Build the layered chute ``0 < z < h(x, y)`` on rank 0 and distribute it.

    ``surface`` is a vectorized ``h(x, y) -> array`` or a number (a flat layer).
    ``nx × ny`` rectangles extruded in ``nz`` layers, ``(nx+1)(ny+1)(nz+1)`` vertices:
    ``cell='tetrahedron'``: each rectangle cut into two triangles along a diagonal chosen
    by ``diagonal`` ('left', 'right', 'alternating', 'alternating-left'), ``6 nx ny nz``
    tetrahedra; ``cell='hexahedron'``: ``nx ny nz`` trilinear hexahedra (``diagonal``
    unused), on which a flat layer's z-only states are discretized column-independently.
    ``partition``: ``'graph'``, dolfinx's (PT-Scotch on the cells' dual graph), or
    ``'columns'``, every column of cells on one rank (:func:`column_blocks`: blocks of
    the ``nx × ny`` rectangles), so that a column's nodes are shared by the ranks of the
    neighbouring blocks only (what the column multigrid's solves need; the graph
    partitioner cuts a mesh of flat cells between layers: on 28 layers of cells 8 times
    wider than high, every column on 2 ranks).
    Raises :class:`geometry.motion.MeshMotionError` if ``surface`` is not admissible.
    """
    if cell not in ("tetrahedron", "hexahedron"):
        raise ValueError(f"cell must be 'tetrahedron' or 'hexahedron', got {cell!r}")
    if diagonal not in _DIAGONALS:
        raise ValueError(f"diagonal must be one of {sorted(_DIAGONALS)}, got {diagonal!r}")
    if partition not in PARTITIONS:
        raise ValueError(f"partition must be one of {PARTITIONS}, got {partition!r}")
    for name, n in (("nx", nx), ("ny", ny), ("nz", nz)):
        if int(n) != n or n < 1:
            raise ValueError(f"{name} must be a positive integer, got {n}")
    if not (Lx > 0 and Ly > 0):
        raise ValueError(f"Lx and Ly must be positive, got {Lx}, {Ly}")
    Lx, Ly, nx, ny, nz = float(Lx), float(Ly), int(nx), int(ny), int(nz)
    levels = layer_levels(nz, grading)
    partitioner = None
    if partition == "columns":
        column_blocks(nx, ny, comm.size)  # refuses too few rectangles before any work
        partitioner = _column_partitioner(nx, ny, nz)

    gmshio = _import_gmshio()
    t0 = time.perf_counter()
    if comm.rank == 0:
        points, cells, facets = _structured_slab(Lx, Ly, nx, ny, levels, diagonal, cell)
        with _gmsh_session() as gmsh:
            previous = gmsh.model.getCurrent() if gmsh.model.list() else None
            gmsh.model.add("chute")
            gmsh.model.setCurrent("chute")
            try:
                _gmsh_model(gmsh, points, cells, facets)
                t_gmsh = time.perf_counter() - t0
                with _partitioned_by(gmshio, partitioner):
                    msh, cell_tags, facet_tags = gmshio.model_to_mesh(gmsh.model, comm, 0,
                                                                      gdim=3)
            finally:
                gmsh.model.remove()
                if previous is not None and previous in gmsh.model.list():
                    gmsh.model.setCurrent(previous)
    else:
        t_gmsh = 0.0
        with _partitioned_by(gmshio, partitioner):
            msh, cell_tags, facet_tags = gmshio.model_to_mesh(None, comm, 0, gdim=3)
    t_dolfinx = time.perf_counter() - t0 - t_gmsh

    # Column and layer of every local node from its input (gmsh) index.
    node = np.asarray(msh.geometry.input_global_indices, dtype=np.int64)
    column, layer = node // (nz + 1), node % (nz + 1)
    i, j = column % (nx + 1), column // (nx + 1)
    zeta = levels[layer]
    x = _coordinates(msh)
    if not (np.array_equal(x[:, 0], Lx * i / nx) and np.array_equal(x[:, 1], Ly * j / ny)
            and np.array_equal(x[:, 2], zeta)):
        raise RuntimeError("dolfinx geometry nodes do not match their input indices")
    slab_jacobians = corner_jacobians(x, _cell_nodes(msh))
    if slab_jacobians.size and np.min(slab_jacobians) <= 0.0:
        raise RuntimeError("the flat slab has degenerate or inverted cells")

    chute = Chute(msh=msh, cell_tags=cell_tags, facet_tags=facet_tags, Lx=Lx, Ly=Ly, nx=nx,
                  ny=ny, nz=nz, grading=float(grading), diagonal=diagonal, levels=levels,
                  layer=layer, column=column, zeta=zeta, cell=cell,
                  slab_jacobians=slab_jacobians,
                  h_nodes=np.ones_like(zeta))
    move_to_surface(chute, surface)
    log.info("chute %g×%g, %d×%d×%d (grading %g): %d %s cells; gmsh %.2fs, dolfinx %.2fs",
             Lx, Ly, nx, ny, nz, grading, msh.topology.index_map(3).size_global, cell, t_gmsh,
             t_dolfinx)
    return chute

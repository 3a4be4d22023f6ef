"""Mesh motion of the layered chute: stretch the columns to a new surface.

Each local geometry node keeps its ``(x, y)`` and its layer coordinate ``ζ`` (fixed at
build time) and moves to

    z = ζ h,

``h`` the new surface height at the node.  Before anything is written the candidate
mesh is checked (collectively, on every rank):

- ``h > 0`` and finite at every node;
- every cell keeps the orientation it has in the flat unit slab (not inverted);
- every cell's quality ``q = min (J / J_slab) / h̄`` — the Jacobian determinant of its
  map (at each corner, for a hexahedron; ``6 × volume`` for a tetrahedron) relative to
  the same cell's in the flat unit slab, over the cell's mean height ``h̄`` — is at least
  ``min_quality`` (not collapsed; ``q = 1`` for a flat layer).

A refused motion raises :class:`MeshMotionError` naming the worst cell or node and
leaves the mesh as it was.  For ``h`` given as a function of ``(x, y)`` (constant
along columns) every tetrahedron, and every hexahedron's corner, has a vertical edge,
and ``q`` is the ratio of that edge's column height to ``h̄``: no cell inverts, and
only ``h ≤ 0`` or an ``h`` that changes by a factor ``1/min_quality`` across one cell
is refused.  ``h`` given per node may vary along a column and then invert cells.

The dolfinx 0.5.2–specific geometry accessors are in :mod:`geometry.cells`.  A motion
reads and writes only what :class:`Layered` lists, so this module does not import
:mod:`geometry.chute` (which builds the mesh and calls :func:`move_to_surface`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Protocol

import numpy as np
from mpi4py import MPI

from geometry.cells import _cell_nodes, _coordinates, corner_jacobians

#: A surface height: a vectorized h(x, y), a number, or h at the local geometry nodes.
Surface = Callable[[np.ndarray, np.ndarray], np.ndarray] | float | np.ndarray


class Layered(Protocol):
    """What a motion uses of a layered mesh (:class:`geometry.chute.Chute` is one)."""

    comm: MPI.Comm
    msh: object            # dolfinx.mesh.Mesh
    zeta: np.ndarray       # ζ of every local geometry node
    slab_jacobians: np.ndarray  # corner Jacobians of the flat unit slab
    h_nodes: np.ndarray    # h at the nodes, as last moved to


class MeshMotionError(ValueError):
    """A mesh motion that would make a degenerate mesh; the mesh is left unchanged."""


@dataclasses.dataclass(frozen=True)
class Quality:
    """Global quality figures of a (candidate) chute mesh."""

    min_height: float  # smallest h at a node
    min_quality: float  # smallest q over the cells (negative: inverted)
    max_quality: float
    num_inverted: int  # cells with q ≤ 0
    num_collapsed: int  # cells with 0 < q < min_quality
    worst_cell_centroid: tuple[float, float, float]
    lowest_node: tuple[float, float]  # (x, y) of the node with the smallest h


def heights_at_nodes(chute: Layered, surface: Surface) -> np.ndarray:
    """``h`` at every local geometry node from a callable ``h(x, y)``, a number or an array."""
    n = chute.zeta.shape[0]
    if callable(surface):
        x = _coordinates(chute.msh)
        h = np.asarray(surface(x[:, 0].copy(), x[:, 1].copy()), dtype=np.float64)
        h = np.broadcast_to(h, (n,)).copy()
    elif np.ndim(surface) == 0:
        h = np.full(n, float(surface))
    else:
        h = np.array(surface, dtype=np.float64)
        if h.shape != (n,):
            raise ValueError(f"surface array must have one value per local geometry node "
                             f"({n},), got shape {h.shape}")
    return h


def quality(chute: Layered, h: np.ndarray | None = None, min_quality: float = 1e-3) -> Quality:
    """Quality of the chute stretched to heights ``h`` at the nodes (collective).

    ``h`` defaults to the current surface, :meth:`Chute.surface_height_at_nodes`.
    """
    comm = chute.comm
    h = chute.h_nodes if h is None else h
    x = _coordinates(chute.msh).copy()
    cells = _cell_nodes(chute.msh)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # inf h: 0 · inf
        x[:, 2] = chute.zeta * h
        h_mean = h[cells].mean(axis=1)
        q = (corner_jacobians(x, cells) / chute.slab_jacobians).min(axis=1) / h_mean
    q = np.where(np.isfinite(q) & (h_mean > 0), q, -np.inf)

    inf = np.inf
    if h.size:  # a non-finite height ranks below every finite one
        lowest = int(np.where(np.isfinite(h), h, -inf).argmin())
        local_h = (float(np.where(np.isfinite(h[lowest]), h[lowest], -inf)), float(h[lowest]),
                   tuple(x[lowest, :2]))
    else:
        local_h = (inf, inf, (0.0, 0.0))
    if q.size:
        worst = int(q.argmin())
        local_q = (float(q[worst]), tuple(x[cells[worst]].mean(axis=0)))
    else:
        local_q = (inf, (0.0, 0.0, 0.0))
    _, min_h, lowest_xy = min(comm.allgather(local_h), key=lambda t: t[0])
    min_q, centroid = min(comm.allgather(local_q), key=lambda t: t[0])
    # Ghost cells are held by more than one rank; count owned cells only.
    owned = np.arange(q.size) < chute.msh.topology.index_map(3).size_local
    counts = np.array([np.count_nonzero(owned & (q <= 0)),
                       np.count_nonzero(owned & (q > 0) & (q < min_quality))])
    counts = comm.allreduce(counts, op=MPI.SUM)
    max_q = comm.allreduce(float(q[owned].max()) if np.any(owned) else -inf, op=MPI.MAX)
    return Quality(min_height=min_h, min_quality=min_q, max_quality=max_q,
                   num_inverted=int(counts[0]), num_collapsed=int(counts[1]),
                   worst_cell_centroid=tuple(float(c) for c in centroid),
                   lowest_node=tuple(float(c) for c in lowest_xy))


def check_quality(chute: Layered, h: np.ndarray | None = None,
                  min_quality: float = 1e-3) -> Quality:
    """:func:`quality`, raising :class:`MeshMotionError` if the mesh would be degenerate."""
    report = quality(chute, h, min_quality)
    if not (np.isfinite(report.min_height) and report.min_height > 0):
        x, y = report.lowest_node
        raise MeshMotionError(f"surface height h = {report.min_height:.6g} at (x, y) = "
                              f"({x:.6g}, {y:.6g}): h must be positive and finite; "
                              f"mesh left unchanged")
    where = "(%.6g, %.6g, %.6g)" % report.worst_cell_centroid
    if report.num_inverted:
        raise MeshMotionError(f"{report.num_inverted} inverted cell(s); worst q = "
                              f"{report.min_quality:.3g} at centroid {where}; mesh left unchanged")
    if report.num_collapsed:
        raise MeshMotionError(f"{report.num_collapsed} collapsed cell(s) with quality below "
                              f"{min_quality:g}; worst q = {report.min_quality:.3g} at centroid "
                              f"{where}; mesh left unchanged")
    return report


def move_to_surface(chute: Layered, surface: Surface, min_quality: float = 1e-3) -> Quality:
    """Stretch every column to the surface ``h``: ``z = ζ h`` (collective).

    ``surface`` is a vectorized ``h(x, y)``, a number, or an array of ``h`` at the local
    geometry nodes (the order of ``msh.geometry.x``).  Edits ``msh.geometry.x[:, 2]`` in
    place after :func:`check_quality` has passed; raises :class:`MeshMotionError` and
    changes nothing otherwise.  Returns the quality figures of the new mesh.
    """
    h = heights_at_nodes(chute, surface)
    report = check_quality(chute, h, min_quality)
    _coordinates(chute.msh)[:, 2] = chute.zeta * h
    chute.h_nodes = h
    return report

"""The layered chute mesh and its column-stretching motion.

References: the exact volume and boundary areas of ``h = h0 + b x + a cos(2πy/Ly)``
(the P1 interpolant integrates a linear function exactly, and the trapezoid rule a
full period of a cosine, so these are exact to rounding); the free-surface area
``∫∫ √(1 + |∇h|²) dx dy`` by adaptive quadrature, approached at the fitted rate 2.
"""

import numpy as np
import pytest
import ufl
from dolfinx import cpp, fem
from mpi4py import MPI
from scipy import integrate

from geometry import (
    PARTITIONS,
    Chute,
    MeshMotionError,
    Tags,
    build_chute,
    column_blocks,
    layer_levels,
    move_to_surface,
    quality,
)

LX, LY = 3.0, 2.0
H0, A, B = 1.0, 0.3, -0.1


def wavy(x, y):
    return H0 + B * x + A * np.cos(2 * np.pi * y / LY)


def flat_wave(x, y):
    return 0.8 + 0.2 * np.sin(2 * np.pi * x / LX) * np.cos(2 * np.pi * y / LY)


def measures(chute: Chute) -> dict[str, float]:
    """Volume and the six tagged areas, assembled by dolfinx (one compiled form)."""
    msh = chute.msh
    names = ["volume", *Tags.FACETS]
    select = fem.Constant(msh, np.zeros(len(names)))
    ds = chute.ds()
    integrand = select[0] * chute.dx()(Tags.VOLUME) + sum(
        select[k + 1] * ds(tag) for k, tag in enumerate(Tags.FACETS.values()))
    form = fem.form(integrand)
    out = {}
    for k, name in enumerate(names):
        select.value = np.eye(len(names))[k]
        out[name] = msh.comm.allreduce(fem.assemble_scalar(form), op=MPI.SUM)
    return out


def exact_measures() -> dict[str, float]:
    side = LX * (H0 + A) + B * LX**2 / 2
    return {"volume": LX * LY * (H0 + B * LX / 2), "bottom": LX * LY, "inlet": LY * H0,
            "outlet": LY * (H0 + B * LX), "side_y0": side, "side_y1": side}


def exact_surface_area() -> float:
    k = 2 * np.pi / LY
    value, _ = integrate.quad(lambda y: np.sqrt(1 + B**2 + (A * k * np.sin(k * y))**2), 0, LY,
                              epsabs=1e-13, epsrel=1e-13, limit=200)
    return LX * value


def owned_nodes(chute: Chute) -> np.ndarray:
    return np.arange(chute.msh.geometry.index_map().size_local)


def test_layer_levels_graded():
    levels = layer_levels(6, grading=4.0)
    t = np.diff(levels)
    assert levels[0] == 0.0 and levels[-1] == 1.0
    assert t[-1] / t[0] == pytest.approx(4.0, rel=1e-13)
    np.testing.assert_allclose(t[1:] / t[:-1], 4.0 ** (1 / 5), rtol=1e-13)
    np.testing.assert_array_equal(layer_levels(4), [0, 0.25, 0.5, 0.75, 1])
    with pytest.raises(ValueError):
        layer_levels(3, grading=0.0)


MESHES = [("tetrahedron", "alternating"), ("tetrahedron", "left"), ("tetrahedron", "right"),
          ("hexahedron", "alternating")]
CELLS = ["tetrahedron", "hexahedron"]


@pytest.mark.parallel
@pytest.mark.parametrize("partition", PARTITIONS)
@pytest.mark.parametrize("cell, diagonal", MESHES)
def test_counts_tags_and_columns(comm, cell, diagonal, partition):
    nx, ny, nz = 5, 3, 4
    chute = build_chute(LX, LY, wavy, nx, ny, nz, grading=3.0, comm=comm, diagonal=diagonal,
                        cell=cell, partition=partition)
    msh = chute.msh
    assert msh.topology.index_map(3).size_local > 0  # every rank holds a part
    assert msh.topology.cell_type.name == chute.cell == cell
    counts = chute.counts()
    per_prism, per_quad = (6, 2) if cell == "tetrahedron" else (1, 1)
    assert counts == {"cells": per_prism * nx * ny * nz,
                      "vertices": (nx + 1) * (ny + 1) * (nz + 1),
                      "facets_bottom": per_quad * nx * ny, "facets_surface": per_quad * nx * ny,
                      "facets_inlet": per_quad * ny * nz, "facets_outlet": per_quad * ny * nz,
                      "facets_side_y0": per_quad * nx * nz, "facets_side_y1": per_quad * nx * nz}

    # Conforming: the exterior facets are exactly the tagged ones, each tagged once.
    # (compared on owned facets: the two lists treat ghost facets differently)
    msh.topology.create_connectivity(2, 3)
    n_owned = msh.topology.index_map(2).size_local
    exterior = cpp.mesh.exterior_facet_indices(msh.topology)
    exterior = exterior[exterior < n_owned]
    tagged, multiplicity = np.unique(chute.facet_tags.indices, return_counts=True)
    assert np.all(multiplicity == 1)
    np.testing.assert_array_equal(tagged[tagged < n_owned], exterior)
    assert comm.allreduce(exterior.size) == 2 * per_quad * (nx * ny + nx * nz + ny * nz)
    np.testing.assert_array_equal(chute.cell_tags.values, Tags.VOLUME)
    assert len(set(Tags.FACETS.values()) | {Tags.VOLUME}) == 7 and Chute.Tags is Tags

    # Every tagged facet lies on its plane (z = h(x, y) for the surface).
    x = msh.geometry.x
    on_plane = {Tags.BOTTOM: lambda p: p[..., 2],
                Tags.SURFACE: lambda p: p[..., 2] - wavy(p[..., 0], p[..., 1]),
                Tags.INLET: lambda p: p[..., 0], Tags.OUTLET: lambda p: p[..., 0] - LX,
                Tags.SIDE_Y0: lambda p: p[..., 1], Tags.SIDE_Y1: lambda p: p[..., 1] - LY}
    for tag, distance in on_plane.items():
        facets = chute.facet_tags.find(tag)
        nodes = cpp.mesh.entities_to_geometry(msh._mesh, 2, facets, False)
        assert np.max(np.abs(distance(x[nodes])), initial=0.0) < 1e-14

    # Columns: nodes share (x, y) exactly; z = ζ h; globally one node per (column, layer).
    i, j = chute.column % (nx + 1), chute.column // (nx + 1)
    np.testing.assert_array_equal(x[:, 0], LX * i / nx)
    np.testing.assert_array_equal(x[:, 1], LY * j / ny)
    np.testing.assert_array_equal(x[:, 2], chute.zeta * wavy(x[:, 0], x[:, 1]))
    np.testing.assert_array_equal(chute.zeta, layer_levels(nz, 3.0)[chute.layer])
    owned = owned_nodes(chute)
    keys = np.concatenate(comm.allgather(chute.column[owned] * (nz + 1) + chute.layer[owned]))
    np.testing.assert_array_equal(np.sort(keys), np.arange((nx + 1) * (ny + 1) * (nz + 1)))

    # Every tetrahedron has exactly one vertical edge (why column stretching cannot invert);
    # a hexahedron has four, its corners' vertical edges.
    m = 4 if cell == "tetrahedron" else 8
    col = chute.column[msh.geometry.dofmap.array.reshape(-1, m)]
    same = sum((col[:, a] == col[:, b]).astype(int) for a in range(m) for b in range(a + 1, m))
    assert np.all(same == (1 if cell == "tetrahedron" else 4))


def facet_keys(chute: Chute, tag: int, shift) -> set:
    """Global set of the tagged facets' vertex triples, translated by ``-shift``."""
    msh = chute.msh
    facets = chute.facet_tags.find(tag)
    facets = facets[facets < msh.topology.index_map(2).size_local]
    points = msh.geometry.x[cpp.mesh.entities_to_geometry(msh._mesh, 2, facets, False)]
    local = {tuple(sorted(map(tuple, np.round(p - shift, 12)))) for p in points}
    return set().union(*msh.comm.allgather(local))


@pytest.mark.parallel
@pytest.mark.parametrize("cell, diagonal", MESHES)
def test_opposite_sides_match_for_periodicity(comm, cell, diagonal):
    # With a surface periodic in x and y, the facets on y = Ly (x = Lx) are the
    # translates of those on y = 0 (x = 0): periodic P2 conditions need matching edges.
    chute = build_chute(LX, LY, flat_wave, 6, 4, 3, grading=2.0, comm=comm, diagonal=diagonal,
                        cell=cell)
    per_quad = 2 if cell == "tetrahedron" else 1
    y0 = facet_keys(chute, Tags.SIDE_Y0, np.zeros(3))
    assert len(y0) == per_quad * 6 * 3
    assert facet_keys(chute, Tags.SIDE_Y1, np.array([0.0, LY, 0.0])) == y0
    inlet = facet_keys(chute, Tags.INLET, np.zeros(3))
    assert len(inlet) == per_quad * 4 * 3
    assert facet_keys(chute, Tags.OUTLET, np.array([LX, 0.0, 0.0])) == inlet
    assert np.all(chute.slab_jacobians > 0)  # cells are positively oriented


@pytest.mark.parallel
@pytest.mark.parametrize("cell", CELLS)
@pytest.mark.parametrize("grading", [1.0, 4.0])
def test_volume_and_areas_exact(comm, grading, cell):
    chute = build_chute(LX, LY, wavy, 6, 8, 3, grading=grading, comm=comm, cell=cell)
    got = measures(chute)
    for name, value in exact_measures().items():
        assert got[name] == pytest.approx(value, rel=1e-13, abs=1e-13), name


@pytest.mark.parallel
@pytest.mark.parametrize("cell", CELLS)
def test_surface_area_converges_at_second_order(comm, cell):
    exact = exact_surface_area()
    sizes = np.array([8, 16, 32, 64])
    errors = np.array([abs(measures(build_chute(LX, LY, wavy, 2, n, 1, comm=comm, cell=cell))
                           ["surface"] - exact) for n in sizes])
    rates = np.log(errors[1:] / errors[:-1]) / np.log(sizes[:-1] / sizes[1:])
    fitted = -np.polyfit(np.log(sizes), np.log(errors), 1)[0]
    assert errors[-1] / exact < 2e-4
    assert fitted == pytest.approx(2.0, abs=0.05)
    assert rates[-1] == pytest.approx(2.0, abs=0.02)


@pytest.mark.parallel
@pytest.mark.parametrize("cell", CELLS)
def test_motion_round_trip(comm, cell):
    chute = build_chute(LX, LY, wavy, 6, 4, 5, grading=2.0, comm=comm, cell=cell)
    x = chute.msh.geometry.x
    before = x.copy()
    report = move_to_surface(chute, flat_wave)
    np.testing.assert_array_equal(x[:, :2], before[:, :2])
    np.testing.assert_array_equal(x[:, 2], chute.zeta * flat_wave(x[:, 0], x[:, 1]))
    np.testing.assert_array_equal(chute.surface_height_at_nodes(), flat_wave(x[:, 0], x[:, 1]))
    assert report.num_inverted == report.num_collapsed == 0
    grid_x, grid_y = np.meshgrid(LX * np.arange(7) / 6, LY * np.arange(5) / 4)
    assert report.min_height == pytest.approx(flat_wave(grid_x, grid_y).min(), rel=1e-14)
    # the flat slab of volume LX LY stretched to a zero-mean wave about 0.8
    assert measures(chute)["volume"] == pytest.approx(0.8 * LX * LY, rel=1e-13)

    move_to_surface(chute, chute.surface_height_at_nodes() * 0 + 2.5)  # an array per node
    assert measures(chute)["volume"] == pytest.approx(2.5 * LX * LY, rel=1e-13)
    move_to_surface(chute, wavy)
    assert np.max(np.abs(x - before)) <= 1e-14


@pytest.mark.parallel
@pytest.mark.parametrize("cell", CELLS)
def test_flat_mesh_has_unit_quality(comm, cell):
    chute = build_chute(LX, LY, 0.7, 3, 3, 3, grading=2.0, comm=comm, cell=cell)
    report = quality(chute, chute.surface_height_at_nodes())
    assert report.min_quality == pytest.approx(1.0, rel=1e-12)
    assert report.max_quality == pytest.approx(1.0, rel=1e-12)


def solve_column_problem(chute: Chute, degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Solve -Δu = 1 + cos 3z, u = 0 on the bottom, natural elsewhere; owned (z, u) pairs."""
    import ufl
    from dolfinx.fem import petsc
    from petsc4py import PETSc

    V = fem.FunctionSpace(chute.msh, ("Lagrange", degree))
    u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
    z = ufl.SpatialCoordinate(chute.msh)[2]
    a = fem.form(ufl.inner(ufl.grad(u), ufl.grad(v)) * ufl.dx)
    L = fem.form((1 + ufl.cos(3 * z)) * v * ufl.dx)
    bottom = fem.locate_dofs_topological(V, 2, chute.facet_tags.find(Tags.BOTTOM))
    bc = fem.dirichletbc(PETSc.ScalarType(0), bottom, V)
    A = petsc.assemble_matrix(a, bcs=[bc])
    A.assemble()
    b = petsc.assemble_vector(L)
    petsc.apply_lifting(b, [a], [[bc]])
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    petsc.set_bc(b, [bc])
    ksp = PETSc.KSP().create(chute.comm)
    ksp.setOperators(A)
    ksp.setType("preonly")
    ksp.getPC().setType("lu")
    ksp.getPC().setFactorSolverType("mumps")
    uh = fem.Function(V)
    ksp.solve(b, uh.vector)
    assert ksp.getConvergedReason() > 0
    uh.x.scatter_forward()
    n = V.dofmap.index_map.size_local
    values = (V.tabulate_dof_coordinates()[:n, 2], uh.x.array[:n].copy())
    ksp.destroy(), A.destroy(), b.destroy()
    return values


@pytest.mark.parallel
@pytest.mark.parametrize("degree", [1, 2])
def test_hexahedra_keep_column_states_uniform(comm, degree):
    # A problem whose data depend on z only has a z-only solution; on the flat hexahedral
    # chute (tensor-product elements) the discrete solution is one too, column by column,
    # with natural conditions on the ends and sides: what a clean uniform flow needs.
    chute = build_chute(LX, LY, 1.3, 5, 3, 4, grading=3.0, comm=comm, cell="hexahedron")
    z, u = (np.concatenate(comm.allgather(a)) for a in solve_column_problem(chute, degree))
    levels = np.unique(np.round(z, 12))
    assert len(levels) == degree * 4 + 1
    spread = max(np.ptp(u[np.round(z, 12) == level]) for level in levels)
    assert u.max() > 0.3 and spread < 1e-13


def assert_refused(chute, surface, message):
    x = chute.msh.geometry.x
    before, h_before = x.copy(), chute.surface_height_at_nodes()
    with pytest.raises(MeshMotionError, match=message):
        move_to_surface(chute, surface)
    np.testing.assert_array_equal(x, before)
    np.testing.assert_array_equal(chute.surface_height_at_nodes(), h_before)


@pytest.mark.parallel
def test_refuses_nonpositive_height(comm):
    chute = build_chute(LX, LY, wavy, 6, 4, 2, comm=comm)
    # h = 0 only at the single column (x, y) = (2, 1)
    assert_refused(chute, lambda x, y: np.hypot(x - 2.0, y - 1.0), r"h = 0 at \(x, y\) = \(2, 1\)")
    assert_refused(chute, lambda x, y: 1 - 2 * (x > 2.9), r"h = -1 at \(x, y\) = \(3, ")
    assert_refused(chute, lambda x, y: np.where(y > 1.9, np.nan, 1.0), r"h = nan at .*, 2\)")
    assert_refused(chute, lambda x, y: np.where(x < 0.1, np.inf, 1.0), r"h = inf at .* \(0,")


@pytest.mark.parallel
@pytest.mark.parametrize("cell", CELLS)
def test_refuses_inverted_and_collapsed_cells(comm, cell):
    nz = 3
    chute = build_chute(LX, LY, 1.0, 4, 4, nz, comm=comm, cell=cell)
    below = chute.levels[nz - 1]
    top = chute.layer == nz
    # Per-node heights that are not constant along the columns can fold the top layer.
    assert_refused(chute, np.where(top, 0.5 * below, 1.0), r"\d+ inverted cell")
    assert_refused(chute, np.where(top, below * (1 + 1e-6), 1.0), r"collapsed cell")
    # A column-wise surface with one column nearly at zero height collapses its cells.
    def spike(x, y):
        return 1 - (1 - 1e-6) * ((np.abs(x - 1.5) < 0.1) & (np.abs(y - 1.0) < 0.1))

    assert_refused(chute, spike, r"collapsed cell.* centroid \(1\.\d+, [01]\.")
    # Any positive height that is constant along columns inverts nothing, however rough:
    # every cell has a vertical edge (q is that column's height over the cell's mean).
    rough = np.exp(np.random.default_rng(7).uniform(-7, 7, 25))[chute.column]
    report = quality(chute, rough)
    assert report.num_inverted == 0 and report.min_quality > 0
    with pytest.raises(ValueError, match="one value per local geometry node"):
        move_to_surface(chute, np.ones(3))


@pytest.mark.parallel
@pytest.mark.parametrize("cell", CELLS)
def test_p1_function_of_the_surface(comm, cell):
    chute = build_chute(LX, LY, wavy, 4, 3, 2, comm=comm, cell=cell)
    V = fem.FunctionSpace(chute.msh, ("Lagrange", 1))
    node = chute.node_of_p1_dof(V)
    dof_x = V.tabulate_dof_coordinates()
    np.testing.assert_allclose(chute.msh.geometry.x[node], dof_x, rtol=0, atol=1e-14)
    h = fem.Function(V)
    h.x.array[:] = chute.surface_height_at_nodes()[node]
    np.testing.assert_allclose(h.x.array, wavy(dof_x[:, 0], dof_x[:, 1]), rtol=0, atol=1e-14)
    with pytest.raises(ValueError, match="scalar P1 \\(Q1\\)"):
        chute.node_of_p1_dof(fem.FunctionSpace(chute.msh, ("Lagrange", 2)))
    # ∫_bottom h ds integrates the interpolant of h: exactly the chute's volume
    integral = chute.msh.comm.allreduce(
        fem.assemble_scalar(fem.form(h * chute.ds()(Tags.BOTTOM))), op=MPI.SUM)
    assert integral == pytest.approx(exact_measures()["volume"], rel=1e-13)


@pytest.mark.serial
def test_gmsh_session_is_left_as_found():
    import signal

    import gmsh

    ctrl_c = signal.getsignal(signal.SIGINT)
    gmsh.initialize()
    try:
        gmsh.model.add("mine")
        gmsh.option.setNumber("General.Terminal", 1)
        build_chute(LX, LY, 1.0, 2, 2, 2, comm=MPI.COMM_SELF)
        assert gmsh.model.getCurrent() == "mine"
        assert "chute" not in gmsh.model.list()
        assert gmsh.option.getNumber("General.Terminal") == 1
    finally:
        gmsh.finalize()
    # and builds again after the caller has finalized
    assert build_chute(LX, LY, 1.0, 2, 2, 2, comm=MPI.COMM_SELF).counts()["cells"] == 48
    signal.signal(signal.SIGINT, ctrl_c)  # importing gmsh reset it; build_chute must not
    build_chute(LX, LY, 1.0, 2, 2, 2, comm=MPI.COMM_SELF)
    assert signal.getsignal(signal.SIGINT) is ctrl_c


def test_column_blocks_split_the_rectangles_evenly():
    """The column partition's blocks: each rank one block (a full rectangle of the grid's
    rectangles), the blocks' sizes within one grid line of each other, every rectangle
    owned once."""
    for nx, ny, parts in [(5, 3, 1), (5, 3, 2), (56, 28, 2), (28, 14, 3), (64, 20, 4),
                          (7, 7, 5), (3, 1, 3)]:
        owner = column_blocks(nx, ny, parts)
        counts = np.bincount(owner.ravel(), minlength=parts)
        assert owner.shape == (nx, ny) and counts.sum() == nx * ny and counts.min() > 0
        for rank in range(parts):  # a block: the bounding box of its rectangles, full
            i, j = np.nonzero(owner == rank)
            assert counts[rank] == (np.ptp(i) + 1) * (np.ptp(j) + 1), (nx, ny, parts, rank)
        assert counts.max() - counts.min() <= max(nx, ny), (nx, ny, parts, counts)
    with pytest.raises(ValueError, match="without cells"):
        column_blocks(1, 1, 2)


@pytest.mark.parallel
@pytest.mark.parametrize("cell", ["tetrahedron", "hexahedron"])
def test_the_column_partition_keeps_every_column_on_one_rank(comm, cell):
    """Cells 8 times wider than high, 12 layers: dolfinx's graph partitioner puts cells of
    one rectangle on two ranks (at 28 layers it cut between layers, every column on both),
    the column partition keeps each rectangle's cells on one rank, the block's, and the
    mesh is the same mesh: volume, areas and the interior facets' area (with the ghost
    cells that ∫ dS needs)."""
    nx, ny, nz = 12, 6, 12
    Lx, Ly = 8.0 * nx / nz, 8.0 * ny / nz
    found = {}
    for partition in PARTITIONS:
        chute = build_chute(Lx, Ly, flat_wave, nx, ny, nz, comm=comm, cell=cell,
                            partition=partition)
        msh = chute.msh
        cells = msh.topology.index_map(3).size_local
        m = 4 if cell == "tetrahedron" else 8
        col = chute.column[msh.geometry.dofmap.array.reshape(-1, m)[:cells]]
        rectangle = (col % (nx + 1)).min(axis=1) * ny + (col // (nx + 1)).min(axis=1)
        mine = np.unique(rectangle)
        everyone = comm.allgather(mine)
        shared = sum(np.isin(mine, other).sum() for r, other in enumerate(everyone)
                     if r != comm.rank)
        interior = msh.comm.allreduce(fem.assemble_scalar(fem.form(
            1.0 * ufl.dS(domain=msh))), op=MPI.SUM)
        found[partition] = (comm.allreduce(int(shared)), measures(chute), interior)
        if partition == "columns":
            owner = column_blocks(nx, ny, comm.size).ravel()
            assert np.all(owner[mine] == comm.rank)
    assert found["columns"][0] == 0  # no rectangle on two ranks
    if comm.size > 1 and cell == "tetrahedron":
        assert found["graph"][0] > 0  # what the column partition is for
    for key, value in found["graph"][1].items():
        assert found["columns"][1][key] == pytest.approx(value, rel=1e-13, abs=1e-13), key
    assert found["columns"][2] == pytest.approx(found["graph"][2], rel=1e-12)


def test_rejects_bad_arguments(comm):
    with pytest.raises(ValueError, match="partition"):
        build_chute(LX, LY, 1.0, 2, 2, 2, comm=comm, partition="metis")
    with pytest.raises(ValueError, match="diagonal"):
        build_chute(LX, LY, 1.0, 2, 2, 2, comm=comm, diagonal="crossed")
    with pytest.raises(ValueError, match="cell"):
        build_chute(LX, LY, 1.0, 2, 2, 2, comm=comm, cell="prism")
    with pytest.raises(ValueError, match="nz"):
        build_chute(LX, LY, 1.0, 2, 2, 0, comm=comm)
    with pytest.raises(MeshMotionError):
        build_chute(LX, LY, -1.0, 2, 2, 2, comm=comm)


@pytest.mark.parallel
def test_the_partition_is_the_same_on_every_build(comm):
    """PT-Scotch with several threads partitioned one chute differently on every call
    (2026-12-16: 23394/22956, 22956/23736, 23736/22898 cells on 2 ranks); with one thread
    (``geometry.chute`` sets SCOTCH_PTHREAD_NUMBER) every build owns the same cells."""
    import os

    assert os.environ.get("SCOTCH_PTHREAD_NUMBER") == "1"
    owned = []
    for _ in range(3):
        chute = build_chute(60.0, 20.0, 2.0, 30, 12, 3, comm=comm)
        n = chute.msh.topology.index_map(3).size_local
        x = chute.msh.geometry.x[: chute.msh.geometry.index_map().size_local]
        owned.append((n, np.round(x, 10).tobytes()))
    assert owned[1] == owned[0] and owned[2] == owned[0]

r"""The spectrum of M⁻¹S on the chute: what sets the iterative Stokes solver's iterations
(30-34 with the block upper-triangular preconditioner since the night of 2026-12-17,
17-18 with exact velocity solves; 45-66 and 35 with the block-diagonal one it amounted to
before).

The block preconditioner of ``fullmodel.solvers.StokesSolver`` (``"gmres"``) stands in
for the Schur complement S = B A⁻¹ Bᵀ with the pressure mass matrix M/η.  With exact
velocity solves its iteration count is set by the eigenvalues of (S, M/η), computed
here densely on small chutes of the report's point (the inflow column state, walls,
inlet): their range, how it changes with the mesh, and where the extreme modes live
(the share of a mode's M-norm on the bottom, the free surface and the inlet face).
Also the two alternatives a reader would try first: least-squares commutator (LSC,
with diag(A) as the velocity scaling) and ``selfp`` (B diag(A)⁻¹ Bᵀ).

    python benchmarks/stokes_schur_spectrum.py \
        [--output benchmarks/results/stokes_schur_spectrum.json]
"""

from __future__ import annotations

import argparse
import json
import logging
import pathlib
import sys
import time

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from mpi4py import MPI

from common.cli import add_output_option
from comparison.report.compute import full_chute_case
from comparison.report.config import load as load_report_config
from fullmodel.case import Case
from fullmodel.simulation import Simulation

ROOT = pathlib.Path(__file__).resolve().parents[1]
MESHES = [(8.0, 8, 3.0, 3, 4), (16.0, 16, 4.0, 4, 4), (16.0, 16, 4.0, 4, 8)]


def _csr(mat):
    indptr, indices, values = mat.getValuesCSR()
    return sp.csr_matrix((values, indices, indptr), shape=mat.getSize())


def spectrum(Lx, nx, Ly, ny, nz) -> dict:
    d = full_chute_case(load_report_config("full"), "/tmp/schur-spectrum")
    d["mesh"].update(Lx=Lx, nx=nx, Ly=Ly, ny=ny, nz=nz)
    d["solver"] = {"stokes": "iterative"}
    sim = Simulation(Case.from_dict(d), comm=MPI.COMM_SELF)
    solver = sim.stokes
    solver.assemble_operator()
    A = _csr(solver.A.getNestSubMatrix(0, 0))
    B = _csr(solver.A.getNestSubMatrix(1, 0))
    M = -_csr(solver._pc_blocks[1]).toarray()  # the preconditioner holds -M/η
    S = B @ spla.splu(A.tocsc()).solve(B.T.toarray())
    ev, vec = sla.eigh(S, M)
    x = sim.Q.tabulate_dof_coordinates()
    z_top = x[:, 2].max()
    where = {"bottom": x[:, 2] <= 1e-9, "surface": x[:, 2] >= z_top - 1e-9,
             "inlet": x[:, 0] <= 1e-9}
    bands = []
    for lo, hi in [(0, 0.2), (0.2, 0.4), (0.4, 0.6), (0.6, 1.0), (1.0, 10.0)]:
        sel = np.where((ev >= lo) & (ev < hi))[0]
        if sel.size == 0:
            continue
        shares = {k: float(np.mean([np.sum(vec[m, j] ** 2) / np.sum(vec[:, j] ** 2)
                                    for j in sel])) for k, m in where.items()}
        bands.append({"range": [lo, hi], "modes": int(sel.size), "share": shares})
    Cinv = sp.diags(1 / A.diagonal())
    L = (B @ Cinv @ B.T).toarray()
    middle = (B @ Cinv @ A @ Cinv @ B.T).toarray()
    Linv = np.linalg.inv(L)
    lsc = np.sort(np.linalg.eigvals(Linv @ middle @ Linv @ S).real)
    selfp = sla.eigh(S, L, eigvals_only=True)
    return {"mesh": {"Lx": Lx, "nx": nx, "Ly": Ly, "ny": ny, "nz": nz},
            "h0": sim.h0, "pressure_dofs": int(S.shape[0]),
            "mass": {"min": float(ev[0]), "max": float(ev[-1]),
                     "condition": float(ev[-1] / ev[0]), "bands": bands},
            "lsc": {"min": float(lsc[0]), "max": float(lsc[-1]),
                    "condition": float(lsc[-1] / lsc[0])},
            "selfp": {"min": float(selfp[0]), "max": float(selfp[-1]),
                      "condition": float(selfp[-1] / selfp[0])}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_output_option(ap, "JSON file of the results",
                      default=str(ROOT / "benchmarks/results/stokes_schur_spectrum.json"))
    ap.add_argument("--short", action="store_true", help="the smallest mesh only (CI)")
    args = ap.parse_args(argv)
    logging.getLogger("fullmodel").setLevel(logging.WARNING)
    logging.getLogger("geometry").setLevel(logging.WARNING)
    t0 = time.perf_counter()
    rows = [spectrum(*m) for m in (MESHES[:1] if args.short else MESHES)]
    doc = {"benchmark": "stokes_schur_spectrum", "point": "report (delta0 1.5, G 0.2, J0 0.2)",
           "meshes": rows, "wall_s": time.perf_counter() - t0}
    pathlib.Path(args.output).write_text(json.dumps(doc, indent=1) + "\n")
    for r in rows:
        m = r["mesh"]
        print(f"{m['nx']}x{m['ny']}x{m['nz']}: eig(S, M/eta) in [{r['mass']['min']:.3f}, "
              f"{r['mass']['max']:.3f}] (condition {r['mass']['condition']:.1f}); LSC "
              f"{r['lsc']['condition']:.1f}, selfp {r['selfp']['condition']:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

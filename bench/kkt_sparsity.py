"""Sparsity of the eco NLP's KKT matrix for the class 232 with N loaded wagons at vehicle
fidelity on the first km of CH_StGallen_Wil (issue #17, "Speed").

Usage::

    python bench/kkt_sparsity.py --wagons 1,3,10,40 --km 4 --out /tmp    # dump (the package's venv)
    python3 bench/kkt_sparsity.py --analyse /tmp/kkt_10w_4km.npz        # analyse (needs scipy)

The dump is the eco NLP as ``solve_eco`` transcribes it (from the stretched flat-out run,
unsolved): the constraint Jacobian and the Lagrangian's Hessian (every multiplier 1) at the
start, with a name for every variable and row (state, body, interval, point). The analysis
(scipy is not a dependency of the package: run it with a Python that has it) prints their
nonzeros per row and column, the densest by name, and the fill of a sparse LU of the KKT
matrix ``[H + I, J^T; J, -1e-6 I]`` under a symmetric minimum-degree ordering (SuperLU's
``MMD_AT_PLUS_A``, no pivoting): nonzeros of L and the LU's flops, ``sum_j 2 l_j u_j``;
then the same with the couplings of the per-point "hub" variables removed (every row's
entries in the segments' length factors, in the reference body's speed, in its chainage),
to tell how much of the fill they cause.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


class _Stop(Exception):
    pass


def capture(wagons: int, km: float):
    """The eco NLP's transcription (and its start) as ``solve_eco`` builds it, unsolved."""
    from bench_eco_wagons import _route

    from rail_ocp.model.train_model import ModelOptions, TrainModel
    from rail_ocp.ocp import eco
    from rail_ocp.ocp.transcription import Transcription
    from rail_ocp.ocp.warm_start import quasi_static
    from rail_ocp.scenario.consist import load_consist

    train = load_consist("class232_freight", wagons=wagons, load="loaded", fidelity="vehicle")
    model = TrainModel(train, _route(km), ModelOptions(yaw=False))
    settings = eco.EcoSettings()
    flat = eco.flat_out_run(model, settings.limit_width_m)
    warm = quasi_static(model, flat)
    trip = 1.1 * float(flat.time_s[-1])
    scale_J = max(0.5 * model.train.mass_kg * float(flat.speed_mps.max()) ** 2, 1.0)
    ocp = eco.eco_problem(model, trip, settings, scale_J)
    got = {}
    orig = Transcription.solve

    def grab(self, w0, bounds, *a, **k):
        got["tr"], got["w0"], got["bounds"] = self, w0, bounds
        raise _Stop

    Transcription.solve = grab
    try:
        eco._solve(ocp, eco._stretched(warm, trip), trip, settings)
    except _Stop:
        pass
    finally:
        Transcription.solve = orig
    return model, got["tr"], got["w0"], got["bounds"]


def names(tr) -> tuple[list[str], list[str]]:
    """A name for every NLP variable and constraint row."""
    lay, nx, d = tr.layout, tr.nx, tr.d
    st = list(tr.problem.model.state_names) + (["time [s]"] if tr.distance else [])
    var = []
    for col in range(lay.nz // nx):
        k, j = (col - 1) // d, (col - 1) % d + 1
        var += [f"{s} @int{k}.pt{j}" if col else f"{s} @start" for s in st]
    var += [f"control{i}" for i in range(lay.nw - lay.nz - lay.n_segments)]
    var += [f"factor{i}" for i in range(lay.n_segments)]
    rows = []
    ineq = []
    for c in tr.problem.constraints:
        if np.isfinite(c.upper):
            ineq.append(f"{c.name or 'path'} (upper)")
        if np.isfinite(c.lower):
            ineq.append(f"{c.name or 'path'} (lower)")
    if tr.problem.voltage_offset_V is not None:
        ineq = ["drive (upper)", "drive (lower)", *ineq]
    for k in range(tr.n_int):
        rows += [f"res {s} @int{k}.pt{j}" for j in range(1, d + 1) for s in st]
        rows += [f"{q} @int{k}.pt{j}" for j in range(1, d + 1) for q in ineq]
    rows += [f"event{i}" for i in range(tr.n_constraints - len(rows))]
    return var, rows


def dump(wagons: int, km: float, out: Path) -> None:
    """The Jacobian and Hessian (at the start, all multipliers 1) with the names, to ``out``."""
    _, tr, w0, _ = capture(wagons, km)
    solver = tr.solver
    jac = solver.get_function("nlp_jac_g")
    hess = solver.get_function("nlp_hess_l")
    pn = np.concatenate([tr.p, [0.0], [e.position_m for e in tr.events]])
    _, jv = jac(w0, pn)
    lam = np.ones(tr.n_constraints)
    hv = hess(w0, pn, 1.0, lam)
    jsp = jac.sparsity_out(1)
    r, c = (np.array(a) for a in jsp.get_triplet())
    hsp = hess.sparsity_out(0)
    hr, hc = (np.array(a) for a in hsp.get_triplet())
    var, rows = names(tr)
    np.savez(
        out,
        jr=r,
        jc=c,
        jv=np.array(jv.nonzeros()),
        jshape=jsp.shape,
        hr=hr,
        hc=hc,
        hv=np.array(hv.nonzeros()),
        hshape=hsp.shape,
        var=np.array(var),
        rows=np.array(rows),
        info=np.array([wagons, km, tr.n_int, tr.nx]),
        ref_speed=tr.problem.model.state_names[tr.problem.speed_index],
        ref_position=tr.problem.model.state_names[0],
    )


def analyse(path: Path) -> None:
    """Run with a Python that has scipy (not a dependency of the package)."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    z = np.load(path)
    wagons, km, n_int, nx = z["info"]
    J = sp.csc_matrix((z["jv"], (z["jr"], z["jc"])), shape=tuple(z["jshape"]))
    H = sp.csc_matrix((z["hv"], (z["hr"], z["hc"])), shape=tuple(z["hshape"]))
    var, rows = list(z["var"]), list(z["rows"])
    Hs = H + sp.triu(H, 1).T
    n, m = J.shape[1], J.shape[0]
    print(
        f"\n=== {wagons:g} wagons, {km:g} km: {n_int:g} intervals, nx {nx:g}, {n} variables, {m} constraints"
    )
    print(
        f"jac_g nnz {J.nnz} ({J.nnz / m:.1f} per row); hess (upper) nnz {H.nnz}, full {Hs.nnz} ({Hs.nnz / n:.1f} per column)"
    )
    for label, M, nm, axis in (
        ("Jacobian columns", J, var, 0),
        ("Jacobian rows", J, rows, 1),
        ("Hessian columns", Hs, var, 0),
    ):
        cnt = np.asarray((M != 0).sum(axis=axis)).ravel()
        order = np.argsort(-cnt)[:8]
        print(f"  densest {label}: " + "; ".join(f"{nm[i]} {cnt[i]}" for i in order))
        print(f"    median {np.median(cnt):.0f}, 99th pct {np.percentile(cnt, 99):.0f}, max {cnt.max()}")
    # per-variable-kind counts (state name without the point)
    cnt = np.asarray((Hs != 0).sum(axis=0)).ravel()
    cntj = np.asarray((J != 0).sum(axis=0)).ravel()
    kinds = {}
    for i, v in enumerate(var):
        key = v.split(" @")[0]
        kinds.setdefault(key, []).append((cnt[i], cntj[i]))
    print("  per state (median Hessian column nnz, median Jacobian column nnz):")
    for key, vals in kinds.items():
        if key.startswith("control"):
            continue
        a = np.array(vals)
        print(f"    {key:45s} {np.median(a[:, 0]):6.0f} {np.median(a[:, 1]):6.0f}")
    vstate = np.array([v.split(" @")[0] for v in var])
    rstate = np.array([r.split(" @")[0].removeprefix("res ") for r in rows])
    J0, H0 = J.tocoo(), H.tocoo()

    def fill(J: sp.coo_matrix, H: sp.coo_matrix, label: str) -> None:
        Hs = (H + sp.triu(H, 1).T).tocsc()
        K = sp.bmat([[Hs + sp.eye(n), J.T], [J, -1e-6 * sp.eye(m)]], format="csc")
        t0 = time.process_time()
        lu = spla.splu(K, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
        dt = time.process_time() - t0
        lc = np.diff(lu.L.tocsc().indptr).astype(float)
        uc = np.diff(lu.U.tocsr().indptr)
        print(
            f"  {label:42s} nnz(K) {K.nnz:7d} nnz(L) {lu.L.nnz:8d} ({lu.L.nnz / K.nnz:.1f} x)"
            f" LU flops {2 * np.sum(lc * uc):.3g}, largest column of L {int(lc.max())}, splu {dt:.2f} s"
        )

    def without(hubs: list[str]) -> tuple[sp.coo_matrix, sp.coo_matrix]:
        """J and H without the hub variables' entries in other states' rows and columns."""
        hub = np.isin(vstate, hubs)
        keep = ~hub[J0.col] | (rstate[J0.row] == vstate[J0.col])
        Jx = sp.coo_matrix((J0.data[keep], (J0.row[keep], J0.col[keep])), shape=J0.shape)
        keep = (H0.row == H0.col) | ~(hub[H0.row] | hub[H0.col]) | (vstate[H0.row] == vstate[H0.col])
        Hx = sp.coo_matrix((H0.data[keep], (H0.row[keep], H0.col[keep])), shape=H0.shape)
        return Jx, Hx

    factors = sorted({v for v in vstate if v.startswith("factor")})
    ref_speed = [str(z["ref_speed"])]
    ref_position = [str(z["ref_position"])]
    fill(J0, H0, "as built")
    fill(*without(factors), "without the length factors' couplings")
    fill(*without(ref_speed), "without the reference speed's")
    fill(*without(factors + ref_speed + ref_position), "without those and the reference chainage's")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--wagons", default="3,10")
    ap.add_argument("--km", type=float, default=4.0)
    ap.add_argument("--analyse", nargs="*", type=Path, help="analyse these dumps (needs scipy)")
    ap.add_argument("--out", type=Path, default=Path("/tmp"))
    args = ap.parse_args()
    if args.analyse:
        for path in args.analyse:
            analyse(path)
        return
    for w in (int(x) for x in args.wagons.split(",")):
        dump(w, args.km, args.out / f"kkt_{w}w_{args.km:g}km.npz")


if __name__ == "__main__":
    main()

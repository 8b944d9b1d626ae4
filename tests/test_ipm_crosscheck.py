"""The interior-point solutions against cvxpy + Clarabel on the same problems: A_k and P.

The problems are the ones an elastic update solves (the book-placing demonstration, the
position and orientation LMI fits of one adaptation, captured from ``adapt``) and the
P-QLF hinge problems of LASA motions and the 3-D demonstration. The solutions (not only
the objective values) are compared: the LMI least-squares problem is strictly convex, so
its minimiser is unique, and with a tight tolerance both solvers must find the same A_k.
The hinge problem has a unique minimiser when the hinge is active at the optimum
(objective > 0); when the margin can be met everywhere (objective 0) every P of a whole
region is optimal and only the objectives are compared.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from benchmarks.emp_update import make_task
from emp_core.adapt.elastic import ElasticMotionPolicy
from emp_core.data.datasets import load_demo, load_lasa
from emp_core.data.preprocess import preprocess
from emp_core.ds import lmi as lmi_module
from emp_core.ds.lmi import fit_lpv_matrices, fit_lpv_matrices_cvxpy, lpv_objective
from emp_core.ds.lyapunov import fit_p_convex, fit_p_convex_cvxpy, hinge_objective
from emp_core.ds.policy import Se3Policy
from emp_core.geometry.rotations import quat_multiply, quaternion_from_rotvec

DATA = Path(__file__).resolve().parents[1] / "data"
BOOK = DATA / "se3_demos" / "book_placing.h5"

pytestmark = pytest.mark.filterwarnings("ignore:Solution may be inaccurate")


def _book():
    return preprocess(load_demo(BOOK, demo="demo_001"))


def _update_problems(K: int) -> list[dict]:
    """The two LMI problems (position, orientation) of one elastic update of a K-Gaussian
    policy: the end object moved 10 cm and yawed 30 deg."""
    demo = _book()
    policy = Se3Policy.fit(demo, n_components=K)
    task = make_task(demo, policy)
    nominal = dict(task.nominal_object_poses)
    emp = ElasticMotionPolicy(policy, demo, task)
    moved = dict(nominal)
    yaw = quaternion_from_rotvec([0.0, 0.0, np.deg2rad(30.0)])
    qn = quat_multiply(yaw, nominal["end_object"][3:])
    moved["end_object"] = np.concatenate([nominal["end_object"][:3] + [0.1, -0.05, 0.0], qn])
    captured: list[dict] = []
    real = lmi_module.fit_lpv_matrices_batch_with_lmi

    def record(problems, tol=lmi_module.DEFAULT_TOL):
        captured.extend(dict(p) for p in problems)
        return real(problems, tol=tol)

    lmi_module.fit_lpv_matrices_batch_with_lmi = record
    try:
        res = emp.adapt(moved)
    finally:
        lmi_module.fit_lpv_matrices_batch_with_lmi = real
    assert res.report.ok, res.report.reason
    assert len(captured) == 2
    return captured


@pytest.fixture(scope="module", params=[4, 8])
def update_problems(request):
    return _update_problems(request.param)


def _rel(A, B):
    return float(np.linalg.norm(A - B) / np.linalg.norm(B))


@pytest.mark.parametrize("which", [0, 1], ids=["position", "orientation"])
def test_lmi_solutions_match_clarabel(update_problems, which):
    p = update_problems[which]
    data = (p["x_rel"], p["xdot"], p["gamma"], p["P"])
    kw = {k: p[k] for k in ("eps", "max_norm", "rate")}
    Ac = fit_lpv_matrices_cvxpy(*data, **kw)
    A_tight = fit_lpv_matrices(*data, tol=1e-8, **kw)
    A_default = fit_lpv_matrices(*data, **kw)  # tol 1e-3, as in the elastic update
    K = Ac.shape[0]
    # the minimiser is unique: both solvers find it (Clarabel's own accuracy is ~1e-5 in A)
    assert _rel(A_tight, Ac) < 1e-3
    for k in range(K):
        assert _rel(A_tight[k], Ac[k]) < 5e-3, k
    # at the update's tolerance the objective is within 1 + tol of the optimum, and the A_k
    # are still the same matrices to a few per cent
    f_c = lpv_objective(Ac, *data[:3])
    assert lpv_objective(A_tight, *data[:3]) <= f_c * (1.0 + 1e-7)
    assert lpv_objective(A_default, *data[:3]) <= f_c * (1.0 + 1e-3)
    assert _rel(A_default, Ac) < 3e-2
    # both satisfy the certified LMI (the interior point exactly, Clarabel to its tolerance)
    P, rate, eps = p["P"], kw["rate"], kw["eps"]
    for A in (A_tight, A_default):
        Q = np.swapaxes(A, 1, 2) @ P + P @ A + 2.0 * rate * P
        assert np.linalg.eigvalsh(Q)[:, -1].max() <= -eps * (1.0 - 1e-9)


def _lasa_pairs(name):
    demos = load_lasa(name, DATA)
    X = np.vstack([np.asarray(d.positions) - np.asarray(d.positions)[-1] for d in demos])
    V = np.vstack([np.asarray(d.velocities()) for d in demos])
    return X, V


@pytest.mark.parametrize(
    ("source", "margin"),
    [("Sshape", 0.05), ("CShape", 0.3), ("Leaf_1", 0.05), ("Snake", 0.3), ("book", 0.3)],
)
def test_p_qlf_solutions_match_clarabel(source, margin):
    if source == "book":
        d = _book()
        X = np.asarray(d.positions) - np.asarray(d.positions)[-1]
        V = np.asarray(d.velocities())
    else:
        X, V = _lasa_pairs(source)
    kw = {"weighting": "normalized", "margin": margin, "reweight_iterations": 0}
    P = fit_p_convex(X, V, **kw)
    Pc = fit_p_convex_cvxpy(X, V, **kw)
    j = hinge_objective(P, X, V, weighting="normalized", margin=margin)
    jc = hinge_objective(Pc, X, V, weighting="normalized", margin=margin)
    assert jc > 0.1  # the hinge is active at the optimum: a unique minimiser
    assert j == pytest.approx(jc, rel=1e-8)
    assert np.abs(P - Pc).max() < 1e-6
    assert np.trace(P) == pytest.approx(1.0, abs=1e-12)
    assert np.linalg.eigvalsh(P)[0] >= 1e-2 * (1.0 - 1e-12)


def test_p_qlf_zero_objective_region_both_optimal():
    # the 3-D demonstration with margin 0.05: the margin holds at every sample for a whole
    # region of P (objective 0), so the two solvers may return different optimal P
    d = _book()
    X = np.asarray(d.positions) - np.asarray(d.positions)[-1]
    V = np.asarray(d.velocities())
    kw = {"weighting": "normalized", "margin": 0.05, "reweight_iterations": 0}
    P, Pc = fit_p_convex(X, V, **kw), fit_p_convex_cvxpy(X, V, **kw)
    for Q in (P, Pc):
        assert hinge_objective(Q, X, V, weighting="normalized", margin=0.05) <= 1e-9

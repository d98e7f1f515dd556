"""Independent symbolic derivation (sympy) of M, the Coriolis vector and B from first principles.

Kinetic energy of two rigid bodies: the follower (mass m2 + mo2, inertia I2) at (x2, y2) and the
leader (mass m1 + mo1, inertia I1) at (x1, y1) from (1)-(2). Generalised forces from the virtual
work of the wheel forces tau/r at the two wheel contact points (REP-103: the right wheel is at -b
along the leader's y axis).
"""

import numpy as np
import pytest
import sympy as sp

from dmr_dynamics.model import DMRModel, DMRParams, case_params

x2, y2, th2, th1 = sp.symbols("x2 y2 th2 th1")
q = sp.Matrix([x2, y2, th2, th1])
qd = sp.Matrix(sp.symbols("x2d y2d th2d th1d"))
h1, h2, b, r, mA, mB, I1, I2 = sp.symbols("h1 h2 b r mA mB I1 I2", positive=True)
tR, tL = sp.symbols("tR tL")

p1 = sp.Matrix([x2 + h2 * sp.cos(th2) + h1 * sp.cos(th1), y2 + h2 * sp.sin(th2) + h1 * sp.sin(th1)])
v1 = p1.jacobian(q) * qd
T = (mB * (qd[0] ** 2 + qd[1] ** 2) + I2 * qd[2] ** 2 + mA * (v1.T * v1)[0] + I1 * qd[3] ** 2) / 2
M_sym = sp.hessian(T, qd).applyfunc(sp.simplify)
# Coriolis/centrifugal vector from Lagrange's equations: d/dt(dT/dqd) - dT/dq = M qdd + C.
C_sym = sp.Matrix(
    [
        sum(
            (sp.diff(M_sym[i, j], q[k]) - sp.Rational(1, 2) * sp.diff(M_sym[j, k], q[i])) * qd[j] * qd[k]
            for j in range(4)
            for k in range(4)
        )
        for i in range(4)
    ]
)
heading = sp.Matrix([sp.cos(th1), sp.sin(th1)])
lateral = sp.Matrix([-sp.sin(th1), sp.cos(th1)])
pR, pL = p1 - b * lateral, p1 + b * lateral
Q_sym = pR.jacobian(q).T * heading * tR / r + pL.jacobian(q).T * heading * tL / r

SYMS = (h1, h2, b, r, mA, mB, I1, I2)
M_fn = sp.lambdify((q, *SYMS), M_sym, "numpy")
C_fn = sp.lambdify((q, qd, *SYMS), C_sym, "numpy")
Q_fn = sp.lambdify((q, tR, tL, *SYMS), Q_sym, "numpy")


def values(p: DMRParams):
    return (p.h1, p.h2, p.b, p.r, p.leader_mass, p.follower_mass, p.I1, p.I2)


PARAMS = [DMRParams(), case_params("unmodeled_dynamics")[1], case_params("parametric_uncertainty")[0], DMRParams(h1=0.02, h2=0.08)]


@pytest.mark.parametrize("params", PARAMS, ids=["table2", "h1=0", "m1+15%", "h1!=h2"])
def test_numeric_model_matches_symbolic(params):
    m = DMRModel(params)
    rng = np.random.default_rng(4)
    for _ in range(25):
        qv = np.array([*rng.normal(size=2), rng.uniform(-3, 3), 0.0])
        qv[3] = qv[2] + rng.uniform(-1.3, 1.3)
        qdv = rng.normal(size=4)
        tau = rng.normal(scale=0.1, size=2)
        np.testing.assert_allclose(m.M(qv), np.array(M_fn(qv, *values(params)), dtype=float), atol=1e-14)
        np.testing.assert_allclose(m.V(qv, qdv) @ qdv, np.array(C_fn(qv, qdv, *values(params)), dtype=float).ravel(), atol=1e-13)
        np.testing.assert_allclose(m.B(qv) @ tau, np.array(Q_fn(qv, *tau, *values(params)), dtype=float).ravel(), atol=1e-13)


def test_printed_a44_is_wrong_when_h1_differs_from_h2():
    p = DMRParams(h1=0.02, h2=0.08)
    M = np.array(M_fn(np.zeros(4), *values(p)), dtype=float)
    assert M[3, 3] == pytest.approx(p.I1 + p.h1**2 * p.leader_mass)
    assert abs(M[3, 3] - (p.I1 + p.h1 * p.h2 * p.leader_mass)) > 1e-5

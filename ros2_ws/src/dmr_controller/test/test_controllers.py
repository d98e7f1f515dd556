"""The controllers against the claims of Section III, on the nominal model."""

import copy
import math

import numpy as np
import pytest

from dmr_controller import CONTROLLERS, make_controller
from dmr_controller.base import Observation
from dmr_controller.smc import PRESETS, SMCConfig
from dmr_controller.trajectory import Sinusoid
from dmr_dynamics.model import DMRModel, DMRParams
from dmr_dynamics.plant import rk4_step


def pose_state(model, ref, dx=0.0, dy=0.0, dth=0.0, dv=0.0, dw=0.0):
    """True (q, z) near the reference sample."""
    p = model.params
    th1, th2 = ref.th1 + dth, ref.th2 + dth
    x1, y1 = ref.x + dx, ref.y + dy
    q = np.array([x1 - p.h2 * math.cos(th2) - p.h1 * math.cos(th1), y1 - p.h2 * math.sin(th2) - p.h1 * math.sin(th1), th2, th1])
    return q, model.z_from_velocity(q, ref.v1 + dv, ref.w1 + dw)


def observe(model, q, z):
    return Observation(model.leader_pose(q), (q[0], q[1], q[2])), model.leader_velocity(q, z)


@pytest.mark.parametrize("boundary_layer", [(0.0, 0.0), (0.1, 0.2)], ids=["sgn", "sat"])
def test_theorem1_sliding_dynamics_on_the_nominal_model(boundary_layer):
    """With u from (21)-(22) and tau from (19), s' = -kappa s - zeta sgn(s) (continuous time)."""
    model = DMRModel(DMRParams())
    traj = Sinusoid(40, polar_origin=(-2.0, 0.0))
    cfg = PRESETS["smc"].with_(boundary_layer=boundary_layer)
    t, h = 7.0, 1e-5
    ref = traj.sample(t)
    q, z = pose_state(model, ref, dx=0.01, dy=-0.008, dth=0.02, dv=0.01, dw=-0.03)
    obs, vel = observe(model, q, z)
    ctrl = make_controller("smc", model, traj.origin, cfg.to_dict())
    tau, info = copy.deepcopy(ctrl).step(obs, vel, ref, 0.1)
    assert not info["saturated"]
    s = {}
    for sign in (+1, -1):
        qn, zn = rk4_step(model, q, z, tau, sign * h)
        o, v = observe(model, qn, zn)
        _, inf = copy.deepcopy(ctrl).step(o, v, traj.sample(t + sign * h), 0.1)
        s[sign] = np.array([inf["s1"], inf["s2"]])
    l1, l2, l3, l4 = cfg.lambdas
    s_dot = (s[1] - s[-1]) / (2 * h) + np.array([l2 * info["e_rho"], l4 * info["e_th"]])  # d/dt of the integrals
    s_now = np.array([info["s1"], info["s2"]])

    def sw(v, layer):
        return np.sign(v) if layer == 0 else np.clip(v / layer, -1, 1)

    switching = np.array([sw(s_now[i], boundary_layer[i]) for i in (0, 1)])
    expected = -np.array(cfg.kappa) * s_now - np.array(cfg.zeta) * switching
    np.testing.assert_allclose(s_dot, expected, rtol=1e-4, atol=1e-6)
    assert np.abs(s_now).min() > 1e-3  # away from the surface: the check means something


def test_every_controller_runs_and_validates_config():
    model = DMRModel()
    traj = Sinusoid(20, polar_origin=(-2.0, 0.0))
    ref = traj.sample(3.0)
    q, z = pose_state(model, ref, 0.02, 0.02, 0.05)
    obs, vel = observe(model, q, z)
    for name in CONTROLLERS:
        tau, info = make_controller(name, model, traj.origin).step(obs, vel, ref, 0.1)
        assert tau.shape == (2,) and np.all(np.isfinite(tau)), name
        (lo_r, hi_r), (lo_l, hi_l) = model.torque_limits(*vel)
        assert lo_r <= tau[0] <= hi_r and lo_l <= tau[1] <= hi_l, name
    with pytest.raises(ValueError, match="gama"):
        make_controller("robust", model, overrides={"gama": 3})
    with pytest.raises(ValueError, match="controller.kappa"):
        make_controller("smc", model, overrides={"kappa": (1.0,)})
    with pytest.raises(ValueError, match="controller.robust"):
        SMCConfig(robust="maybe")
    with pytest.raises(ValueError, match="unknown controller"):
        make_controller("mpc", model)


def test_printed_table_ii_is_kept_as_preset():
    p = PRESETS["paper"]
    assert p.lambdas == (400.0,) * 4 and p.kappa == (25.0, 15.0) and p.gamma == 400.0 and p.L == (10.0, 5.0)
    assert p.coupling == "paper" and p.robust == "paper" and p.boundary_layer == (0.0, 0.0)

"""Relaxed hover (``agents.relaxed_hover``): the spinning vehicle's model, its LQR, the thrust axis in body
coordinates, the allocation around a pinned motor, and a hard-over vehicle flown on in closed loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

import agents
import swarm_env
from agents.relaxed_hover import (
    RelaxedHoverGains,
    design,
    desired_axis_one,
    discretise,
    gains_at,
    linear_model,
    pinned_allocation_one,
)
from swarm_env import ConfigError, FaultSpec, QuadParams
from swarm_env.dynamics import rotation

P = QuadParams()
DT = 0.02


def _nonlinear(x, u, r0):
    """Euler's equations with the rotors' damping (yaw rate held at ``r0``), ``dn/dt = -w x n`` with ``n = (n_x,
    n_y, sqrt(1 - n_x^2 - n_y^2))``, and the first-order torque lag: the model the linearisation is of."""
    J = np.array(P.inertia)
    k = P.equivalent_angular_drag()
    p, q, nx, ny, tx, ty = x
    w = np.array([p, q, r0])
    tau = np.array([tx, ty, 0.0])
    dw = (tau - np.cross(w, J * w) - k * w) / J
    n = np.array([nx, ny, math.sqrt(1.0 - nx * nx - ny * ny)])
    dn = -np.cross(w, n)
    tm = 1.0 / P.motor_bandwidth
    return np.array([dw[0], dw[1], dn[0], dn[1], (u[0] - tx) / tm, (u[1] - ty) / tm])


@pytest.mark.parametrize("r0", [0.0, 4.0, -11.0])
def test_linear_model_is_the_jacobian_of_the_spinning_rigid_body(r0):
    """``(A, B)`` equal central-difference Jacobians of the nonlinear equations at ``(p, q) = 0``, ``n = e3``."""
    A, B = linear_model(P, r0)
    h = 1e-6
    x0, u0 = np.zeros(6), np.zeros(2)
    A_fd = np.column_stack(
        [(_nonlinear(x0 + h * e, u0, r0) - _nonlinear(x0 - h * e, u0, r0)) / (2 * h) for e in np.eye(6)]
    )
    B_fd = np.column_stack(
        [(_nonlinear(x0, u0 + h * e, r0) - _nonlinear(x0, u0 - h * e, r0)) / (2 * h) for e in np.eye(2)]
    )
    np.testing.assert_allclose(A, A_fd, atol=1e-6)
    np.testing.assert_allclose(B, B_fd, atol=1e-6)


def test_lqr_gains_stabilise_every_spin_and_are_the_riccati_solution():
    """Every grid gain stabilises its discretised model, is the discrete LQR gain for the Bryson weights
    (``K = (R + B'PB)^-1 B'PA`` with ``P`` the Riccati solution, checked against the Riccati equation itself), and
    the kernel's interpolation returns it at the grid points."""
    import scipy.linalg

    g = RelaxedHoverGains()
    spins, K = design(P, DT, g)
    assert spins[0] == -g.max_spin and spins[-1] == pytest.approx(g.max_spin) and 0.0 in spins
    Q = np.diag([g.max_rate**-2] * 2 + [g.max_tilt_error**-2] * 2 + [0.0, 0.0])
    R = np.eye(2) * g.max_torque**-2
    out = np.empty((2, 6))
    for i in range(0, spins.size, 8):
        Ad, Bd = discretise(*linear_model(P, spins[i]), DT)
        assert np.abs(np.linalg.eigvals(Ad - Bd @ K[i])).max() < 1.0
        Pr = scipy.linalg.solve_discrete_are(Ad, Bd, Q, R)
        residual = Ad.T @ Pr @ Ad - Pr - Ad.T @ Pr @ Bd @ np.linalg.solve(R + Bd.T @ Pr @ Bd, Bd.T @ Pr @ Ad) + Q
        assert np.abs(residual).max() < 1e-6 * np.abs(Pr).max()
        np.testing.assert_allclose(K[i], np.linalg.solve(R + Bd.T @ Pr @ Bd, Bd.T @ Pr @ Ad), rtol=1e-9, atol=1e-12)
        gains_at(spins, K, spins[i], out)
        np.testing.assert_allclose(out, K[i], rtol=1e-12, atol=1e-12)
    gains_at(spins, K, 0.25 * (spins[3] + 3 * spins[4]), out)  # a quarter of the way back from grid point 4
    np.testing.assert_allclose(out, 0.25 * K[3] + 0.75 * K[4], rtol=1e-12)
    # the discretisation: exp(A dt) and the held input's integral
    A, B = linear_model(P, 7.0)
    Ad, Bd = discretise(A, B, DT)
    np.testing.assert_allclose(Ad, scipy.linalg.expm(A * DT), rtol=1e-12)
    ts = np.linspace(0.0, DT, 2001)
    integrand = np.stack([scipy.linalg.expm(A * t) @ B for t in ts])
    np.testing.assert_allclose(Bd, np.trapezoid(integrand, ts, axis=0), atol=1e-9)


def test_design_rejects_bad_bounds():
    with pytest.raises(ConfigError, match="RelaxedHoverGains.max_torque"):
        RelaxedHoverGains(max_torque=0.0)
    with pytest.raises(ConfigError, match="RelaxedHoverGains.max_rate"):
        RelaxedHoverGains(max_rate=float("nan"))
    with pytest.raises(ConfigError, match="spin_step"):
        RelaxedHoverGains(spin_step=50.0)


def test_desired_axis_is_the_thrust_direction_in_body_coordinates():
    """``n = R^T z_d`` with the simulator's own rotation; the horizontal force is limited to ``max_tilt``."""
    rng = np.random.default_rng(3)
    for _ in range(50):
        att = rng.uniform([-0.6, -0.6, -math.pi], [0.6, 0.6, math.pi])
        f = np.array([*rng.normal(0.0, 3.0, 2), rng.uniform(5.0, 20.0)])
        R = np.array(rotation(*att)).reshape(3, 3)
        zd = f / np.linalg.norm(f)
        tilt = math.atan2(math.hypot(f[0], f[1]), f[2])
        nx, ny, nz, fn = desired_axis_one(att, f[0], f[1], f[2], math.radians(80.0))
        if tilt < math.radians(80.0):
            np.testing.assert_allclose([nx, ny, nz], R.T @ zd, atol=1e-12)
            assert fn == pytest.approx(np.linalg.norm(f))
    # limited: 30 deg asked, 25 allowed; the body frame level and facing north, so n is z_d itself
    fz = P.weight
    nx, ny, nz, fn = desired_axis_one(np.zeros(3), fz * math.tan(math.radians(30.0)), 0.0, fz, math.radians(25.0))
    assert math.degrees(math.atan2(math.hypot(nx, ny), nz)) == pytest.approx(25.0)
    assert ny == pytest.approx(0.0) and nx > 0.0 and fn == pytest.approx(fz / math.cos(math.radians(25.0)))


@pytest.mark.parametrize("s", [0, 1, 2, 3])
def test_pinned_allocation_meets_thrust_and_tilt_torques_around_the_pinned_motor(s):
    """Within the limits the collective and both tilt torques are met exactly and the pinned motor gives its
    thrust; a torque the partner cannot give is cut on its own axis, the other axis's torque and the thrust kept."""
    M = P.mixer()
    lo, hi = np.zeros(4), np.full(4, P.max_thrust)
    lo[s] = hi[s] = 5.5
    out = np.empty(4)
    pinned_allocation_one(s, 13.0, 0.08, -0.05, P.arm_length, lo, hi, 5.5, out)
    np.testing.assert_allclose((M @ out)[:3], [13.0, 0.08, -0.05], atol=1e-12)
    assert out[s] == 5.5 and np.all(out >= 0.0) and np.all(out <= P.max_thrust)
    # pinned at F_max: the partner cannot exceed it, so a torque asking for that is cut to zero on that axis
    lo[s] = hi[s] = P.max_thrust
    pinned_axis = 2 if s < 2 else 1  # My about the rear/front axis, Mx about the left/right one
    other_axis = 3 - pinned_axis
    for sign in (1.0, -1.0):
        torque = np.zeros(2)
        torque[pinned_axis - 1] = sign * 0.1
        torque[other_axis - 1] = 0.05
        pinned_allocation_one(s, 13.0, torque[0], torque[1], P.arm_length, lo, hi, P.max_thrust, out)
        w = M @ out
        assert np.all(out >= 0.0) and np.all(out <= P.max_thrust)
        assert w[other_axis] == pytest.approx(0.05, abs=1e-12) and w[0] == pytest.approx(13.0, abs=1e-12)
        wants_partner_above = out[s ^ 1] == P.max_thrust
        assert w[pinned_axis] == pytest.approx(0.0 if wants_partner_above else sign * 0.1, abs=1e-12)


def _hard_over_run(enabled: bool, seed: int):
    env = swarm_env.parallel_env(
        "random_faults", faults=(FaultSpec(0, "rear", "hard_over", 10.0),), episode_seconds=20.0
    )
    pol = agents.make("smo_ftc", env, relaxed_hover_gains=RelaxedHoverGains(enabled=enabled))
    obs, infos = env.reset(seed=seed)
    pol.reset(seed=seed)
    rows = []
    while env.agents:
        obs, _, _, _, infos = env.step(pol.act(obs, infos))
        if "uav_0" not in infos:
            break
        info = infos["uav_0"]
        rows.append(
            (
                info["time_s"],
                info["status"],
                info["formation_error"][2],
                obs["uav_0"][11],
                pol.diagnostics()["uav_0"]["relaxed_hover_motor"],
            )
        )
    return np.array(rows)


HARD_OVER_26 = (
    "issue 26: the pitch rate the hard-over motor builds before it is latched (0.14-0.16 s) needs its partner above "
    "F_max to undo; the oracle, level at the latch, flies on"
)


@pytest.mark.parametrize(
    "seed", [pytest.param(s, marks=pytest.mark.xfail(strict=True, reason=HARD_OVER_26)) for s in (0, 1)]
)
def test_a_hard_over_vehicle_flies_on_in_relaxed_hover(seed):
    """The rear motor of uav_0 hard-over at full thrust from 10 s during the random_faults loops (noise,
    turbulence, parameter uncertainty): relaxed hover flies it on to the end spinning at about 10 rad/s, with a
    height error RMSE under 3 cm over the last 5 s; with relaxed hover off the same vehicle is lost within 5 s."""
    r = _hard_over_run(True, seed)
    t, status, e_h, yaw_rate, pinned = r.T
    assert t[-1] == pytest.approx(20.0) and (status == 0).all()
    late = t > 15.0
    assert (pinned[late] == 0).all() and (pinned[t < 10.0] == -1).all()
    assert np.abs(yaw_rate[late]).mean() > 5.0  # it spins: yaw is given up
    assert np.sqrt(np.mean(e_h[late] ** 2)) < 0.03
    off = _hard_over_run(False, seed)
    assert off[-1, 0] < 15.0  # lost: the agent left the episode

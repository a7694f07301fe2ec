"""Physics of the simulator core: mixer, equations of motion, integrator, equilibria."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from swarm_env import ConfigError, Limits, QuadParams, SimConfig, SwarmSim
from swarm_env.dynamics import derivative, sincos_array
from swarm_env.leader import LeaderRoute

P = QuadParams()


def rotation(phi, theta, psi):
    """Body -> ground rotation R = Rz(psi) Ry(theta) Rx(phi), built from elementary rotations."""
    cx, sx = math.cos(phi), math.sin(phi)
    cy, sy = math.cos(theta), math.sin(theta)
    cz, sz = math.cos(psi), math.sin(psi)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def hat(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def hover_state(h=0.7, psi=0.0):
    s = np.zeros(16)
    s[0] = 1.0  # away from the leader, which starts at the origin
    s[2] = -h
    s[8] = psi
    s[12:] = P.hover_thrust
    return s


# --------------------------------------------------------------------------- mixer and parameters
def test_mixer_is_invertible_and_closed_form_inverse_matches():
    M = P.mixer()
    assert abs(np.linalg.det(M)) > 1e-6
    np.testing.assert_allclose(P.mixer_inverse() @ M, np.eye(4), atol=1e-12)


def test_mixer_signs_follow_paper_motor_naming():
    M = P.mixer()
    rear, front, left, right = np.eye(4)
    # front pushes up -> nose up (+pitch moment); rear -> nose down
    assert (M @ front)[2] > 0 and (M @ rear)[2] < 0
    # left pushes up -> roll right (+roll moment); right -> roll left (paper 4.2: u4 up => roll decreases)
    assert (M @ left)[1] > 0 and (M @ right)[1] < 0
    # front/rear pair and left/right pair spin opposite ways
    assert (M @ front)[3] > 0 and (M @ rear)[3] > 0 and (M @ left)[3] < 0 and (M @ right)[3] < 0
    assert np.all((M @ np.ones(4))[1:] == 0)


def test_params_validation_messages():
    with pytest.raises(ConfigError, match="mass must be a positive finite number"):
        QuadParams(mass=-1.0)
    with pytest.raises(ConfigError, match="cannot hover"):
        QuadParams(max_thrust=3.0)
    with pytest.raises(ConfigError, match="not positive definite"):
        QuadParams(inertia_xz=0.05)


# --------------------------------------------------------------------------- equations of motion
def test_sincos_matches_numpy_to_an_ulp():
    x = np.concatenate([np.linspace(-1e4, 1e4, 200_001), np.linspace(-7, 7, 100_001)])
    s, c = sincos_array(x)
    assert np.abs(s - np.sin(x)).max() < 4e-16 * max(1.0, 1.0)
    assert np.abs(c - np.cos(x)).max() < 4e-16


@pytest.mark.parametrize("ixz", [0.0, 0.004])
def test_rigid_body_equations_match_newton_euler_in_vector_form(ixz):
    """Eq. 11, 15, 16 (as implemented) against m dV_g/dt = R F_b + m g e3 and J dw/dt = M - w x J w."""
    params = QuadParams(inertia_xz=ixz, drag_linear=(0.2, 0.3, 0.4), drag_angular=(1e-3, 2e-3, 3e-3))
    rng = np.random.default_rng(1)
    J = params.inertia_matrix()
    for _ in range(50):
        s = np.zeros(16)
        s[:3] = rng.normal(size=3)
        s[3:6] = rng.normal(size=3)
        s[6:9] = rng.uniform([-0.6, -0.6, -3], [0.6, 0.6, 3])
        s[9:12] = rng.normal(size=3)
        s[12:] = rng.uniform(0, 6, 4)
        cmd = rng.uniform(0, 6, 4)
        wind = rng.normal(size=3)
        ds = derivative(s, cmd, params, wind=wind)
        R = rotation(*s[6:9])
        vb, w = s[3:6], s[9:12]
        F = s[12:]
        T, mx, my, mz = params.mixer() @ F
        drag_b = -np.array(params.drag_linear) * (vb - R.T @ wind)
        Fb = np.array([0, 0, -T]) + drag_b
        # translational: body derivative relates to inertial acceleration by dV/dt = dVb/dt + w x Vb
        acc_g = R @ (ds[3:6] + np.cross(w, vb))
        np.testing.assert_allclose(params.mass * acc_g, R @ Fb + params.mass * params.gravity * np.array([0, 0, 1]),
                                   atol=1e-9)  # fmt: skip
        np.testing.assert_allclose(ds[0:3], R @ vb, atol=1e-12)
        # rotational
        M = np.array([mx, my, mz]) - np.array(params.drag_angular) * w
        np.testing.assert_allclose(J @ ds[9:12], M - np.cross(w, J @ w), atol=1e-9)
        # Euler kinematics: dR/dt = R [w]x, with dR/dt from the Euler-angle rates
        h = 1e-6
        dR = (rotation(*(s[6:9] + h * ds[6:9])) - rotation(*(s[6:9] - h * ds[6:9]))) / (2 * h)
        np.testing.assert_allclose(dR, R @ hat(w), atol=1e-6)
        # motor lag
        np.testing.assert_allclose(ds[12:], params.motor_bandwidth * (cmd - F), atol=1e-12)


@pytest.mark.parametrize("yaw", [0.0, 0.7])
@pytest.mark.parametrize("ixz", [0.0, 0.004])
def test_hover_linearization_matches_numerical_jacobian(yaw, ixz):
    params = QuadParams(inertia_xz=ixz)
    A, B = params.hover_linearization(yaw)
    s0 = hover_state(psi=yaw)
    u0 = np.full(4, params.hover_thrust)
    h = 1e-6
    An = np.zeros((16, 16))
    Bn = np.zeros((16, 4))
    for j in range(16):
        d = np.zeros(16)
        d[j] = h
        An[:, j] = (derivative(s0 + d, u0, params) - derivative(s0 - d, u0, params)) / (2 * h)
    for j in range(4):
        d = np.zeros(4)
        d[j] = h
        Bn[:, j] = (derivative(s0, u0 + d, params) - derivative(s0, u0 - d, params)) / (2 * h)
    np.testing.assert_allclose(A, An, atol=1e-6)
    np.testing.assert_allclose(B, Bn, atol=1e-6)
    np.testing.assert_allclose(derivative(s0, u0, params), 0.0, atol=1e-12)


@pytest.mark.parametrize(
    "direction, axis, lever",
    [
        ([0, 0, 1, -1], 0, lambda p: 2 * p.arm_length),  # roll: left up, right down
        ([-1, 1, 0, 0], 1, lambda p: 2 * p.arm_length),  # pitch: front up, rear down
        ([1, 1, -1, -1], 2, lambda p: 4 * p.yaw_coefficient),  # yaw: CCW pair up
    ],
)
def test_pure_torque_gives_inertia_predicted_angular_acceleration(direction, axis, lever):
    delta = 0.3
    cmd = P.hover_thrust + delta * np.array(direction, dtype=float)
    s = hover_state()
    s[12:] = cmd  # motors already at the commanded thrust
    expected = lever(P) * delta / P.inertia[axis]
    ds = derivative(s, cmd, P)
    assert ds[9 + axis] == pytest.approx(expected, rel=1e-12)
    assert np.allclose(np.delete(ds[9:12], axis), 0.0, atol=1e-12)
    # the same through the simulator: one 2 ms substep of constant angular acceleration
    sim = SwarmSim(SimConfig(num_followers=1, physics_hz=500, control_hz=500), num_envs=1)
    sim.reset(seed=0)
    sim.set_state(s[None, None])
    sim.step(cmd[None, None])
    assert sim.alive.all()
    rates = sim.state[0, 0, 9:12]
    # rotational drag makes the rate grow slightly less than the drag-free prediction
    assert rates[axis] == pytest.approx(expected * 0.002, rel=2e-3)


def test_hover_equilibrium_holds_for_ten_seconds():
    sim = SwarmSim(SimConfig(num_followers=3), num_envs=2)
    sim.reset(seed=0)
    start = sim.state.copy()
    hover = np.full((2, 3, 4), P.hover_thrust)
    for _ in range(500):  # 10 s at 50 Hz
        sim.step(hover)
        assert sim.alive.all()
    assert np.abs(sim.state[..., :3] - start[..., :3]).max() < 1e-3
    assert np.degrees(np.abs(sim.state[..., 6:8]).max()) < 0.1
    assert np.abs(sim.state[..., 8] - start[..., 8]).max() < math.radians(0.1)


def test_free_fall_matches_half_g_t_squared():
    params = QuadParams(drag_linear=(0, 0, 0), drag_angular=(0, 0, 0))
    cfg = SimConfig(num_followers=1, vehicle=params, leader=LeaderRoute(height=3.5),
                    limits=Limits(ceiling=10.0))  # fmt: skip
    sim = SwarmSim(cfg, num_envs=1)
    sim.reset(seed=0)
    s = sim.state[0, 0].copy()
    s[12:] = 0.0
    sim.set_state(s[None, None])
    z0 = s[2]
    for k in range(1, 41):  # 0.8 s
        sim.step(np.zeros((1, 1, 4)))
        t = k / 50
        assert sim.state[0, 0, 2] - z0 == pytest.approx(0.5 * params.gravity * t**2, rel=1e-12)
        assert sim.measurements[0, 0, 5] == pytest.approx(params.gravity * t, rel=1e-12)
    assert sim.alive.all()


def _vertical_exact(params, h0, F0, cmd, t):
    """Exact solution of the (linear) vertical dynamics: dz = w, dw = g - sum(F)/m - kw/m w, dF = wm (c - F)."""
    m, g, kw, wm = params.mass, params.gravity, params.drag_linear[2], params.motor_bandwidth
    # state (z, w, F_total, 1)
    A = np.array([[0, 1, 0, 0], [0, -kw / m, -1 / m, g], [0, 0, -wm, 4 * wm * cmd], [0, 0, 0, 0]])
    x = scipy.linalg.expm(A * t) @ np.array([-h0, 0.0, 4 * F0, 1.0])
    return x[0], x[1]


def test_rk4_converges_at_fourth_order_on_exact_vertical_solution():
    params = QuadParams()
    cmd = 1.1 * params.hover_thrust
    T = 2.0
    errors = []
    for physics_hz in (20, 40, 80, 160):
        cfg = SimConfig(num_followers=1, vehicle=params, physics_hz=physics_hz, control_hz=10)
        sim = SwarmSim(cfg, num_envs=1)
        sim.reset(seed=0)
        for _ in range(int(T * 10)):
            sim.step(np.full((1, 1, 4), cmd))
        z_exact, w_exact = _vertical_exact(params, cfg.leader.height, params.hover_thrust, cmd, T)
        errors.append(abs(sim.state[0, 0, 2] - z_exact) + abs(sim.state[0, 0, 5] - w_exact))
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all((ratios > 13) & (ratios < 19)), (errors, ratios)  # 2^4 = 16

"""The reference policy's pieces and the results that must hold on the real env (noise on)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import agents
import swarm_env
from agents.allocation import SAT_ALL, SAT_NONE, SAT_YAW, allocate_one
from agents.compensation import compensate
from agents.errors import DesignError
from agents.ismc import IntegralSMC, ISMCGains
from agents.outer_loop import FormationGains, formation_law
from agents.quad_observer import ObserverGains, QuadReducedOrderSMO, quadrotor_smo_design
from swarm_env import FaultSpec, Limits, QuadParams, SimConfig, SwarmSim
from swarm_env.formation import forward_lateral
from swarm_env.leader import LeaderRoute

P = QuadParams()

ISSUE_26 = "issue 26: the reference is not yet revalidated on the rotor-inertia physics (k_q 0.0164, J_r 4e-5)"
"""Why the tests marked with it are expected to fail until the reference is revalidated (strict: they must fail)."""


# --------------------------------------------------------------------------- 1. outer loop
def test_formation_pi_law_converges_on_the_kinematic_model():
    """Eq. 18 unicycles: the follower driven by (V*, w*) of Eq. 23 drives (e_f, e_l) to zero while the
    leader drives the paper's route (straight legs, turns in place)."""
    sched = LeaderRoute(speed=0.1, turn_rate=0.5).schedule()
    d, dt = 0.2, 0.004
    gains = FormationGains(kp=(0.8, 0.8), ki=(0.08, 0.08), max_speed=1.0, max_turn_rate=2.0)
    offset = np.array([-0.3, 0.25])
    x, y, psi = 0.6, 0.9, 1.0  # far from the slot
    integ = np.zeros(2)
    errs, e_log, i_log = [], [], []
    for k in range(int(60 / dt)):
        L = sched.evaluate(k * dt)
        f, l = forward_lateral(x, y, psi, L["x"], L["y"], L["psi"], d)
        e = np.array([f - offset[0], l - offset[1]], dtype=float).ravel()
        integ += e * dt
        v, w = formation_law(e, integ, f, l, psi, L["psi"], L["speed"], L["omega"], d, gains)
        v, w = float(v), float(w)
        x += v * math.cos(psi) * dt
        y += v * math.sin(psi) * dt
        psi += w * dt
        errs.append(np.hypot(*e))
        e_log.append(e)
        i_log.append(integ.copy())
    errs = np.array(errs)
    assert errs[0] > 0.5
    assert errs[int(40 / dt) :].max() < 5e-3  # converged and kept through the leader's turns
    assert errs[-1] < 1e-3
    # once the commands leave saturation the errors follow Eq. 24, de = -(K_P e + K_I int(e)), exactly
    k0 = int(10 / dt)
    e, integ = e_log[k0].copy(), i_log[k0].copy()
    kp, ki = np.array(gains.kp), np.array(gains.ki)
    worst = 0.0
    for k in range(k0, len(e_log) - 1):
        e = e + dt * (-kp * e - ki * integ)
        integ = integ + e * dt
        worst = max(worst, float(np.abs(e - e_log[k + 1]).max()))
    assert worst < 2e-3


def test_formation_law_needs_a_nonzero_control_offset():
    with pytest.raises(DesignError, match=r"singular for a control-point offset d = 0"):
        formation_law(np.zeros(2), np.zeros(2), 0.0, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0, FormationGains())
    env = swarm_env.parallel_env("nominal", formation=swarm_env.Formation(control_offset=0.0))
    with pytest.raises(DesignError, match=r"needs d != 0"):
        agents.make("smo_ftc", env)


# --------------------------------------------------------------------------- 2. inner loop
@pytest.mark.parametrize("channel, step", [(0, 1.2), (1, 0.4), (2, -0.4), (3, 0.6)])
def test_ismc_lyapunov_derivative_is_negative_outside_the_boundary_layer(channel, step):
    """Eq. 28-31 along a simulated step response of each channel (true nonlinear model, rotor lag): ``dV/dt < 0``
    wherever ``|S|`` is outside its (state-dependent) layer and the wrench is delivered (the allocation did not limit
    the channel), after the rotors' lag following the reference jump (4 steps); then back in the layer, on target."""
    sim = SwarmSim(SimConfig(num_followers=1, limits=Limits(arena_half_size=50.0)), 1)
    sim.reset(seed=0)
    ctl = IntegralSMC(P, 0.02)
    ctl.reset(1)
    Minv = P.mixer_inverse()
    lo, hi = np.zeros(4), np.full(4, P.max_thrust)
    psi0 = float(sim.euler[0, 0, 2])
    base = np.array([0.7, 0.0, 0.0, psi0])
    y_ref = base[None].copy()
    S_log, layer_log, sat_log = [], [], []
    step_at = 25
    sat = 0
    for k in range(300):
        if k == step_at:
            y_ref[0, channel] += step
        m = sim.measurements[0]
        S, wrench = ctl(
            np.array([0]), m[:, 0:3], m[:, 3:6], m[:, 6:9], m[:, 9:12], y_ref, np.zeros((1, 4)), np.array([sat])
        )
        F = np.empty(4)
        sat = allocate_one(*wrench[0], Minv, lo, hi, F)
        sim.step(F[None, None])
        S_log.append(S[0, channel])
        layer_log.append(ctl.layer[0, channel])
        sat_log.append(sat == SAT_ALL or (channel == 3 and sat == SAT_YAW))
    assert sim.alive.all()
    S, phi, limited = np.array(S_log), np.array(layer_log), np.array(sat_log)
    Vdot = np.diff(0.5 * S**2) / 0.02
    outside = (np.abs(S[:-1]) > phi[:-1]) & ~limited[:-1]
    outside[: step_at + 4] = False  # before the step, the jump itself and the rotors' lag after it
    assert outside.sum() >= 1  # the channel left its layer after the step (the wide rho(x) brings it back fast)
    assert np.all(Vdot[outside] < 0)
    assert abs(S[-1]) < phi[-1]
    got = np.array([-sim.state[0, 0, 2], *sim.measurements[0, 0, 6:9]])
    err = (y_ref[0] - got + np.pi) % (2 * np.pi) - np.pi
    assert abs(err[channel]) < 0.01


def test_ismc_fault_bound_covers_every_shipped_scenarios_losses():
    """Eq. 31 needs ``|Delta| < rho``: the stated fault bound covers the worst loss of effectiveness (and incipient
    and intermittent level) any shipped scenario draws, and the gains are that bound through the channel gains."""
    g = ISMCGains()
    worst = 0.0
    for name in swarm_env.SCENARIOS:
        fp = swarm_env.make_scenario(name).faults
        if isinstance(fp, swarm_env.FaultProcess):
            kinds = {k for k, w in fp.kinds if w > 0}
            for kind, rng in (("loss_of_effectiveness", fp.loss_of_effectiveness), ("incipient", fp.incipient_final)):
                if kind in kinds:
                    worst = max(worst, 1.0 - rng[0])
        elif fp:
            worst = max(worst, *(1.0 - f.magnitude for f in fp if f.kind == "loss_of_effectiveness"))
    assert 0.4 < worst <= g.fault_bound
    rho = g.fault_gains(P)
    assert rho[0] == pytest.approx(g.fault_bound * P.hover_thrust / P.mass + g.margin[0])
    assert rho[0] > 0.74  # the 30 % loss the issue measured, and more


def test_allocation_meets_the_wrench_and_keeps_priorities():
    Minv, M = P.mixer_inverse(), P.mixer()
    out = np.empty(4)
    lo, hi = np.zeros(4), np.full(4, P.max_thrust)
    assert allocate_one(14.0, 0.05, -0.03, 0.01, Minv, lo, hi, out) == SAT_NONE
    np.testing.assert_allclose(M @ out, [14.0, 0.05, -0.03, 0.01], atol=1e-12)
    # too much yaw: thrust and roll/pitch exact, yaw limited
    assert allocate_one(14.0, 0.05, -0.03, 0.5, Minv, lo, hi, out) == SAT_YAW
    w = M @ out
    np.testing.assert_allclose(w[:3], [14.0, 0.05, -0.03], atol=1e-12)
    assert 0 < w[3] < 0.5 and out.min() >= 0 and out.max() <= P.max_thrust + 1e-12
    # a weak rear motor (max 3.6 N produced): altitude held by the others, yaw given up
    hi_weak = hi.copy()
    hi_weak[0] = 3.6
    assert allocate_one(P.weight + 1.0, 0.0, -0.2, 0.0, Minv, lo, hi_weak, out) in (SAT_NONE, SAT_YAW)
    np.testing.assert_allclose((M @ out)[:3], [P.weight + 1.0, 0.0, -0.2], atol=1e-9)
    assert out[0] <= 3.6 + 1e-12
    # infeasible thrust: attitude kept, thrust reduced
    assert allocate_one(30.0, 0.1, 0.0, 0.0, Minv, lo, hi, out) == SAT_ALL
    np.testing.assert_allclose((M @ out)[1:3], [0.1, 0.0], atol=1e-9)


def test_allocation_leaves_yaw_free_around_a_pinned_motor():
    """A rear motor stuck at 5.5 N and a request for 8 N: roll/pitch need the front at 5.5 N too, so 11 N is the
    least collective thrust with the attitude kept; yaw is left to what that gives (forcing zero yaw torque would
    have put every motor at 5.5 N, 22 N: the vehicle climbs away)."""
    Minv, M = P.mixer_inverse(), P.mixer()
    lo, hi = np.zeros(4), np.full(4, P.max_thrust)
    lo[0] = hi[0] = 5.5
    out = np.empty(4)
    assert allocate_one(8.0, 0.0, 0.0, 0.0, Minv, lo, hi, out) == SAT_ALL
    w = M @ out
    assert w[0] == pytest.approx(11.0, abs=1e-9)
    np.testing.assert_allclose(w[1:3], 0.0, atol=1e-9)
    np.testing.assert_allclose(out, [5.5, 5.5, 0.0, 0.0], atol=1e-9)
    # a weak left motor (at most 1 N) and a large roll request: roll scaled, thrust and yaw as near as they can be
    lo, hi = np.zeros(4), np.full(4, P.max_thrust)
    hi[2] = 1.0
    assert allocate_one(P.weight, 3.0, 0.0, 0.0, Minv, lo, hi, out) == SAT_ALL
    assert np.all(out >= lo - 1e-12) and np.all(out <= hi + 1e-12)
    w = M @ out
    assert 0.0 < w[1] < 3.0 and w[2] == pytest.approx(0.0, abs=1e-9)


def test_compensation_restores_the_desired_thrust():
    F_des = np.array([[3.0, 3.5, 3.4, 3.2]])
    lam = np.array([[0.6, 1.0, 1.05, 1.0]])
    bias = np.array([[0.0, 0.0, 0.0, -0.3]])
    active = np.array([[True, False, True, True]])
    cmd = compensate(F_des, lam, bias, active, P.max_thrust, hold=0.25 * P.mass * P.gravity)
    produced = np.where(active, lam * cmd + bias, cmd)
    np.testing.assert_allclose(produced, F_des)


def test_a_motor_taken_for_dead_gets_a_steady_command():
    """A motor allocated around as not responding (``lambda = 0``, its produced thrust the bias) is commanded the
    hold value, not the thrust it was believed to produce: were it a responding weak motor, commanding that thrust
    would walk it down (``z = lambda c``, then ``c = z``) to zero."""
    F_des = np.array([[3.0, 3.5, 3.4, 2.1]])
    lam = np.array([[1.0, 1.0, 1.0, 0.0]])
    bias = np.array([[0.0, 0.0, 0.0, 2.1]])
    active = np.array([[False, False, False, True]])
    hover = 0.25 * P.mass * P.gravity
    cmd = compensate(F_des, lam, bias, active, P.max_thrust, hold=hover)
    np.testing.assert_allclose(cmd, [[3.0, 3.5, 3.4, hover]])


# --------------------------------------------------------------------------- 6. the quadrotor observer design
def test_quadrotor_observer_design_conditions():
    dsg = quadrotor_smo_design(P)
    assert (dsg.n, dsg.p, dsg.q_d, dsg.q_f) == (16, 12, 2, 4)
    np.testing.assert_allclose(np.sort(dsg.zeros.real), [-P.motor_bandwidth] * 4)  # minimum phase
    np.testing.assert_allclose(dsg.K, 0.0)  # the motor states do not reach the fault-free outputs
    np.testing.assert_allclose(np.linalg.eigvals(dsg.A_z).real, -P.motor_bandwidth)
    assert dsg.theorem1_margin > 0
    # measuring only height and attitude (no rates) breaks the rank condition
    from agents.quad_observer import _linear_model

    A, B, C, D, E = _linear_model(P)
    C_few = C[[2, 6, 7, 8]]  # z, phi, theta, psi
    with pytest.raises(DesignError, match=r"rank condition"):
        from agents.smo import design_reduced_order_smo

        design_reduced_order_smo(A, C_few, E=E)


def test_observer_gains_are_the_designs_and_the_switching_term_reaches_and_keeps_its_layer():
    """Eq. 39 per output block from the design (hand-checked for the velocity block), the layer in which the
    sampled switching term is dead-beat, and the sliding motion: an estimate started 3 m/s off in the vertical
    velocity falls by ``dt (a ||e|| + rho ||e||/(||e|| + delta))`` per step (a constant rate ``rho`` far outside the
    layer, unlike a linear injection), reaches the layer within ``||e0|| / (dt rho)`` steps and stays in it."""
    from agents.quad_observer import _linear_model

    dt, a = 0.02, 10.0
    ob = QuadReducedOrderSMO(P, dt, ObserverGains(ground_effect=False))  # free-air rotors: the hover below is exact
    dsg = quadrotor_smo_design(P)
    np.testing.assert_allclose(ob.rho, dsg.rho_blocks)
    _, _, C, D, E = _linear_model(P)
    rho_v = np.linalg.norm((C @ D)[3:6], 2) * 2.0 + np.linalg.norm((C @ E)[3:6], 2) * 2.0 * P.max_thrust + 0.1
    assert ob.rho[1] == pytest.approx(rho_v) and ob.rho[0] == ob.rho[2] == pytest.approx(0.1)
    assert ob.rho[3] > 0.9 * dsg.rho0 and ob.rho.max() <= dsg.rho0 + 1e-9
    np.testing.assert_allclose(ob.layer, dt * ob.rho / (1.0 - a * dt))
    ob.reset(1)
    y = np.zeros((1, 12))
    y[0, 2] = -0.7
    u = np.full((1, 4), P.mass * P.gravity / 4)
    ob.update([0], y, u)
    ob.y_hat[0, 5] += 3.0
    rho, delta = ob.rho[1], ob.layer[1]
    e, expect, inside = [], [], []
    for k in range(40):
        ob.update([0], y, u)
        e.append(np.linalg.norm(ob.e[0, 3:6]))
        inside.append(e[-1] <= delta)
        if k:
            expect.append(e[-2] * (1 - a * dt) - dt * rho * e[-2] / (e[-2] + delta))
    np.testing.assert_allclose(e[1:], expect, atol=1e-9)
    assert e[0] == pytest.approx(3.0) and e[0] > 5 * delta
    first = inside.index(True)
    assert first <= int(np.ceil(3.0 / (dt * rho))) and all(inside[first:])
    assert e[-1] < 1e-9  # and then vanishes (the gain rho/(||e|| + delta) tends to the dead-beat one)


def test_observer_motor_model_is_the_nominal_rotor_lag():
    """``z1``: the rotor speed lags its command first order (spin-up and spin-down time constants), thrust
    ``k_f w^2``, so ``sqrt(F)`` is first order: after one step from 1 N towards (5, 1, 5, 0.2) N the observer's
    thrusts and their interval averages match the closed form and a fine quadrature (free-air rotors); near the
    ground the interval averages are the Cheeseman-Bennett factor ``1 / (1 - (R / 4h)^2)`` times those."""
    import dataclasses

    params = dataclasses.replace(P, spin_down_time_constant=0.12)
    dt = 0.02
    u = np.array([[5.0, 1.0, 5.0, 0.2]])
    F_bar = {}
    for h, ground_effect in ((0.7, False), (0.3, True)):
        ob = QuadReducedOrderSMO(params, dt, ObserverGains(ground_effect=ground_effect))
        ob.reset(1)
        y = np.zeros((1, 12))
        y[0, 2] = -h
        ob.update([0], y, np.full((1, 4), 1.0))
        ob.update([0], y, u)
        F_bar[ground_effect] = ob.F_bar[0].copy()
    tau = np.where(u[0] > 1.0, params.spin_up_time_constant, params.spin_down_time_constant)
    t = np.linspace(0.0, dt, 20001)
    s = np.sqrt(u[0])[:, None] + (1.0 - np.sqrt(u[0]))[:, None] * np.exp(-t[None, :] / tau[:, None])
    np.testing.assert_allclose(ob.F[0], s[:, -1] ** 2, rtol=1e-12)
    np.testing.assert_allclose(F_bar[False], np.trapezoid(s**2, t, axis=1) / dt, rtol=1e-8)
    factor = 1.0 / (1.0 - (params.rotor_radius / (4 * 0.3)) ** 2)
    assert factor > 1.01
    np.testing.assert_allclose(F_bar[True], factor * F_bar[False], rtol=1e-12)
    assert ob.F[0, 1] == pytest.approx(1.0)  # held


def _kind_run(kind: str, magnitude=None, seed: int = 0):
    """The rear motor of uav_0 faulty from 10 s in the random_faults formation (its noise, turbulence, parameter
    uncertainty); per step: time, reported kind, compensation model and flag, truth, other motors flagged."""
    env = swarm_env.parallel_env(
        "random_faults", faults=(FaultSpec(0, "rear", kind, 10.0, magnitude),), episode_seconds=20.0
    )
    pol = agents.make("smo_ftc", env)
    obs, infos = env.reset(seed=seed)
    pol.reset(seed=seed)
    rows = []
    while env.agents:
        actions = pol.act(obs, infos)
        obs, _, _, _, infos = env.step(actions)
        if "uav_0" not in infos:
            break
        i = pol.index["uav_0"]
        lam, bias, act = pol.observer.model
        info = infos["uav_0"]
        rows.append(
            (
                info["time_s"],
                pol.diagnostics()["uav_0"]["fault_kind"][0],
                lam[i, 0],
                bias[i, 0],
                act[i, 0],
                info["fault_effectiveness"][0],
                info["fault_bias"][0],
                pol.detected[i, 1:].any(),
                info["status"],
                (actions["uav_0"][0] + 1.0) * 0.5 * P.max_thrust,
            )
        )
    names = ("t", "kind", "lam", "bias", "act", "lam_true", "bias_true", "others", "status", "cmd")
    return {k: np.array(v) for k, v in zip(names, zip(*rows, strict=True), strict=True)}


@pytest.mark.parametrize(
    "kind, magnitude, expect",
    [
        ("loss_of_effectiveness", 0.7, "loss_of_effectiveness"),
        pytest.param("bias", -0.5, "bias", marks=pytest.mark.xfail(strict=True, reason=ISSUE_26 + ": read as a loss")),
        ("stuck", None, "stuck"),
    ],
)
def test_fault_kinds_are_recognised_and_compensated(kind, magnitude, expect):
    """Each kind reported in ``diagnostics()["fault_kind"]`` by the end, with the produced-thrust model that
    compensation uses close to the truth (``lambda F + b``), no healthy motor flagged, the vehicle flying on."""
    r = _kind_run(kind, magnitude)
    assert r["status"][-1] == 0 and r["t"][-1] == pytest.approx(20.0)
    assert swarm_env.FAULT_KINDS[r["kind"][-1]] == expect
    assert r["lam"][-1] == pytest.approx(r["lam_true"][-1], abs=0.05)
    assert r["bias"][-1] == pytest.approx(r["bias_true"][-1], abs=0.2)
    assert r["act"][-1] and not r["others"].any()
    assert not (r["kind"][r["t"] < 10.0] != 0).any()


@pytest.mark.parametrize(
    "kind, produced",
    [
        ("hard_over", P.max_thrust),
        pytest.param(
            "float",
            0.0,
            marks=pytest.mark.xfail(strict=True, reason=ISSUE_26 + ": a coasting rotor passes the stuck band"),
        ),
    ],
)
def test_hard_over_and_float_motors_are_recognised_as_not_responding(kind, produced):
    """A motor at full thrust (hard-over) or at none (float) whatever it is commanded: latched as such within
    0.5 s of the onset, its produced thrust what the allocation works around (neither vehicle is recoverable
    with yaw held: its pair's yaw torque cannot be cancelled; the hard-over one flies on in relaxed hover,
    ``tests/test_relaxed_hover.py``)."""
    code = swarm_env.FAULT_KINDS.index(kind)
    for seed in (0, 1):
        r = _kind_run(kind, seed=seed)
        hit = r["kind"] == code
        assert hit.any() and r["t"][hit][0] < 10.5 and hit[np.argmax(hit) :].all()
        assert r["lam"][hit][0] == 0.0 and r["bias"][hit][0] == pytest.approx(produced, abs=0.7)
        # allocated around, commanded the hover thrust of the policy's nominal model (a steady command)
        np.testing.assert_allclose(r["cmd"][hit], 0.25 * P.mass * P.gravity, atol=1e-5)


@pytest.mark.xfail(strict=True, reason=ISSUE_26)
def test_an_intermittent_motor_is_compensated_only_while_its_fault_shows():
    """An intermittent loss (0.5 while active): recognised as intermittent after its first healthy spell, then
    compensated during most of its active time and little of its healthy time."""
    r = _kind_run("intermittent", 0.5)
    inter = r["kind"] == swarm_env.faults.INTERMITTENT
    assert r["status"][-1] == 0 and inter.any()
    after = r["t"] >= r["t"][inter][0]
    on, off = after & (r["lam_true"] < 1.0), after & (r["lam_true"] == 1.0)
    assert on.sum() > 25 and off.sum() > 25
    assert r["act"][on].mean() > 0.8 and r["act"][off].mean() < 0.25
    assert not r["others"].any()


def test_compensation_is_not_taken_for_a_motor_that_does_not_respond():
    """Closed loop, compensation moves a faulty motor's command to keep its produced thrust where it was asked:
    an intermittent fault switching on and off swings the command under a steady produced thrust. The
    non-responding test compares the produced thrust with the thrust asked of the motor, not with its command,
    and a latched motor, commanded a steady thrust, is released when its produced thrust moves anyway. Measured on
    the first 100 ``severe_faults`` episodes: intermittent motors reported stuck/float/hard-over during 0.3 % of
    their time after the onset (against the command: 3.1 %; never released: 4.7 %, and a vehicle lost; with neither,
    4 of the 100 episodes lost their intermittent vehicle, walked down to zero thrust)."""
    from baselines.batched_eval import run_batch

    box, kinds = {}, []

    def factory(venv):
        box["policy"] = agents.make("smo_ftc", venv)
        return box["policy"]

    res = run_batch(
        factory,
        "severe_faults",
        100,
        seed=40000,
        probe=lambda sim, k: kinds.append(box["policy"].observer.kind.reshape(sim.num_envs, -1, 4).copy()),
    )
    faults = box["policy"].env.sim.fault_state()
    kinds = np.stack(kinds)  # (T, E, N, 4)
    t = (np.arange(len(kinds)) * res.dt)[:, None]
    inter = faults["kind"] == swarm_env.faults.INTERMITTENT
    assert inter.sum() >= 25
    after = t >= faults["onset_s"][inter][None, :]  # (T, motors)
    dead = np.isin(kinds[:, inter], (swarm_env.faults.STUCK, swarm_env.faults.FLOAT, swarm_env.faults.HARD_OVER))
    assert dead[after].mean() < 0.01
    assert not res.crashed[inter.any(axis=2)].any()


def _fly(policy: str, scenario: str, seed: int = 0, **overrides):
    env = swarm_env.parallel_env(scenario, **overrides)
    pol = agents.make(policy, env)
    obs, infos = env.reset(seed=seed)
    pol.reset(seed=seed)
    log = []
    while env.agents:
        obs, _, _, _, infos = env.step(pol.act({a: obs[a] for a in env.agents}, infos))
        row = {a: dict(info=infos[a], diag=pol.diagnostics().get(a)) for a in infos}
        log.append(row)
    return env, log


def _series(log, agent, key):
    return np.array([row[agent]["info"][key] if key in row[agent]["info"] else np.nan for row in log if agent in row])


def test_boundary_layer_correction_on_the_quadrotor_observer():
    """The smooth injection alone underestimates a 10 % loss by k / (k + a) (40/50 = 80 %); the linear term
    removes the bias."""
    res = {}
    for correct in (False, True):
        # (the onset after the observer's 1-4 s take-off trim: a fault inside it is partly taken for an offset)
        env = swarm_env.parallel_env(
            "paper_single_fault",
            faults=(FaultSpec(0, "rear", "loss_of_effectiveness", 5.0, 0.9),),
            sensor_noise=None,
            followers=("qball", "qball"),  # the quadrotor observer on both rows
        )
        pol = agents.make("nominal", env)
        obs_ = QuadReducedOrderSMO(P, 0.02, correct_boundary_layer=correct)
        obs_.reset(2)
        obs, infos = env.reset(seed=0)
        est = []
        for _ in range(400):
            o = np.stack([obs[a] for a in env.agents])
            lam, _, _ = obs_.update(np.arange(2), o[:, :12], (o[:, swarm_env.OBS_LAYOUT["prev_command"]] + 1) * 3.0)
            est.append(lam[0, 0])
            obs, *_ = env.step(pol.act(obs))
        res[correct] = np.mean(est[-50:])
    assert res[True] == pytest.approx(0.9, abs=0.005)
    assert 1 - res[False] == pytest.approx(0.1 * 40 / 50, abs=0.005)


# --------------------------------------------------------------------------- results on the real env
def test_paper_single_fault_estimate_isolation_height_and_formation():
    env, log = _fly("smo_ftc", "paper_single_fault")
    t = np.array([row["uav_0"]["info"]["time_s"] for row in log])
    lam = np.array([row["uav_0"]["diag"]["effectiveness_hat"] for row in log])
    det = np.array([row["uav_0"]["diag"]["fault_detected"] for row in log])
    eh = np.array([row["uav_0"]["info"]["formation_error"][2] for row in log])
    ef = np.array([np.hypot(*row["uav_0"]["info"]["formation_error"][:2]) for row in log])
    assert len(t) == 4500 and all(log[-1][a]["info"]["status"] == 0 for a in ("uav_0", "ugv_1"))
    assert np.abs(lam[t >= 37.0, 0] - 0.9).max() < 0.03  # within 0.03 of 0.9 by 2 s after onset
    assert np.abs(lam[t >= 1.0, 1:] - 1.0).max() < 0.035  # healthy motors stay within 0.035 of 1 (0.12 s filter)
    assert not det[t < 35.0].any() and det[t >= 36.0, 0].all() and not det[:, 1:].any()  # isolated, no false alarm
    assert np.abs(eh).max() < 0.05  # height within 5 cm of 0.7 m
    assert ef[(t > 40) & (t < 90)].mean() < 0.03  # the follower rejoins the formation


def test_paper_dual_fault_both_faults_estimated_the_loss_isolated():
    env, log = _fly("smo_ftc", "paper_dual_fault")
    t = np.array([row["uav_0"]["info"]["time_s"] for row in log])
    lam = np.array([row["uav_0"]["diag"]["effectiveness_hat"] for row in log])
    det = np.array([row["uav_0"]["diag"]["fault_detected"] for row in log])
    assert np.abs(lam[t >= 37.0, 0] - 0.9).max() < 0.03
    assert np.abs(lam[t >= 51.0, 3] - 1.05).max() < 0.035  # the noise band of the 0.12 s filter, as the healthy ones
    assert np.abs(lam[t >= 1.0][:, [1, 2]] - 1.0).max() < 0.035
    # the 5 % over-effectiveness is estimated (above) but lies inside the band a detector for +-3 % motor gains and
    # +-20 % inertia must tolerate (3.5 % plus what the turns' inertia error explains): it is not flagged, and not
    # compensated; the nominal cascade's integral action absorbs it (docs/observer.md)
    assert det[t >= 36.0, 0].all() and det[t >= 70.0, 3].mean() < 0.1
    assert not det[t < 49.0, 3].any() and not det[:, 1].any() and not det[:, 2].any()
    assert all(log[-1][a]["info"]["status"] == 0 for a in ("uav_0", "ugv_1"))


def _post_fault_errors(policy: str, seed: int):
    # 40 % loss of the rear motor in the middle of the looping route, sensor noise on: near the physical
    # limit (at hover each motor carries 57 % of F_max; above ~43 % loss there is no authority left)
    fault = (FaultSpec(0, "rear", "loss_of_effectiveness", 10.0, 0.6),)
    env, log = _fly(policy, "nominal", seed=seed, faults=fault, episode_seconds=25.0)
    t = _series(log, "uav_0", "time_s")
    fe = np.array([row["uav_0"]["info"]["formation_error"] for row in log if "uav_0" in row])
    post = (t > 10.0) & (t <= 16.0)
    return (
        float(np.sqrt(np.mean(fe[post, 0] ** 2 + fe[post, 1] ** 2))),
        float(np.abs(fe[post, 2]).max()),
        log[-1]["uav_0"]["info"]["status"],
        len(t),
    )


def test_smo_ftc_beats_the_uncompensated_cascade_and_survives_40_percent_loss():
    for seed in (0, 1):
        f_smo, h_smo, status, steps = _post_fault_errors("smo_ftc", seed)
        f_nom, h_nom, _, _ = _post_fault_errors("nominal", seed)
        assert status == 0 and steps == 1250  # survives the 40 % loss to the end of the episode
        assert f_smo < f_nom and h_smo < h_nom
        assert h_smo < 0.08


def test_policy_interface_and_diagnostics():
    env = swarm_env.parallel_env("random_faults", num_followers=3, param_uncertainty=True)
    assert set(agents.CLASSICAL) == {"smo_ftc", "nominal", "pid", "oracle_ftc"}
    assert set(agents.POLICIES) == {*agents.CLASSICAL, "ppo", "ppo_residual"}
    with pytest.raises(swarm_env.ConfigError, match=r"unknown policy 'smc'; valid policies are smo_ftc"):
        agents.make("smc", env)
    with pytest.raises(swarm_env.ConfigError, match=r"unknown parameter\(s\) \['gain'\]"):
        agents.make("smo_ftc", env, gain=3)
    for name in agents.CLASSICAL:
        pol = agents.make(name, env)
        assert pol.params is env.params  # the nominal model, never the perturbed true one
        obs, infos = env.reset(seed=3)
        pol.reset(seed=3)
        for k in range(30):
            live = {a: obs[a] for a in env.agents if not (k > 10 and a == "uav_1")}  # uav_1 "leaves"
            act = pol.act(live, infos)
            assert set(act) == set(live)
            for v in act.values():
                assert v.shape == (4,) and v.dtype == np.float32 and np.all(np.abs(v) <= 1)
            act.update({a: np.zeros(4, np.float32) for a in env.agents if a not in act})
            obs, _, _, _, infos = env.step(act)
        if name in ("smo_ftc", "oracle_ftc"):
            d = pol.diagnostics()
            assert set(d) == set(env.possible_agents)
            for a in d:
                assert d[a]["effectiveness_hat"].shape == (4,) and d[a]["bias_hat"].shape == (4,)
                assert d[a]["fault_detected"].dtype == bool
    oracle = agents.make("oracle_ftc", env)
    obs, _ = env.reset(seed=0)
    with pytest.raises(swarm_env.ConfigError, match=r"reads the true fault"):
        oracle.act(obs)


def test_residual_action_mode_with_zero_action_flies_the_reference_policy():
    env = agents.residual_env("paper_dual_fault", episode_seconds=40.0)
    ref_env = swarm_env.parallel_env("paper_dual_fault", episode_seconds=40.0)
    ref = agents.make("smo_ftc", ref_env)
    o1, _ = env.reset(seed=5)
    o2, _ = ref_env.reset(seed=5)
    ref.reset(seed=5)

    def zero(value=0.0):
        return {a: np.full(env.action_space(a).shape, value, np.float32) for a in env.agents}

    for _ in range(2000):
        for a in o1:
            np.testing.assert_allclose(o1[a], o2[a], atol=1e-5)
        o1, *_ = env.step(zero())
        o2, *_ = ref_env.step(ref.act(o2))
        if not env.agents:
            break
    assert env.sim.time[0] == pytest.approx(40.0)
    # a residual moves the command by at most residual_scale * F_max
    env.reset(seed=5)
    _, _, _, _, i_zero = env.step(zero())
    env.reset(seed=5)
    _, _, _, _, i_push = env.step(zero(1.0))
    delta = i_push["uav_0"]["thrust_command"] - i_zero["uav_0"]["thrust_command"]
    assert np.all(delta <= 0.2 * P.max_thrust + 1e-9) and np.all(delta > 0)


# --------------------------------------------------------------------------- detection under model mismatch
def _detection_run(faults, episodes=8):
    from baselines.batched_eval import run_batch
    from swarm_env import ParamUncertainty, Turbulence

    mismatch = dict(
        param_uncertainty=ParamUncertainty(mass_rel=0.2, inertia_rel=0.2, motor_gain_rel=0.03),
        wind=(1.0, 0.5, 0.0),
        turbulence=Turbulence(sigma=(0.3, 0.3, 0.15)),
    )
    return run_batch(
        "smo_ftc", "random_faults", episodes, seed=900, record=True, faults=faults, episode_seconds=20.0, **mismatch
    )


def test_detector_tells_a_10_percent_loss_from_20_percent_model_mismatch():
    from swarm_env import FaultProcess

    healthy = _detection_run(None)
    s = healthy.series
    flying = s["flying"][..., None] & np.ones(4, bool)
    assert (s["detected"] & flying).sum() / flying.sum() < 0.01  # under 1 % of healthy motor-time flagged
    loe = _detection_run(
        FaultProcess(
            vehicle_fault_prob=1.0,
            kinds=(("loss_of_effectiveness", 1.0),),
            loss_of_effectiveness=(0.9, 0.9),
            onset_s=(6.0, 8.0),
        )
    )
    onsets = [o for e in range(loe.episodes) for o in loe.episode_metrics(e)[1] if not o["lost_before"]]
    assert len(onsets) >= 14
    within = np.mean([o["detected"] and o["detection_delay_s"] <= 1.0 for o in onsets])
    isolated = np.mean([bool(o["isolated"]) for o in onsets])
    assert within >= 0.85 and isolated >= 0.85, (within, isolated)


def _yaw_torques_asked(headroom):
    """The yaw torque [N m] of the thrusts the cascade's allocation asks of uav_0 at every step of 15 s of the
    ``nominal`` loops (the leader turns in place at its first waypoints), and whether its yaw integrator was held."""
    env = swarm_env.parallel_env("nominal", episode_seconds=15.0)
    pol = agents.make("smo_ftc", env, ismc_gains=ISMCGains(yaw_headroom=headroom))
    obs, infos = env.reset(seed=3)
    pol.reset(seed=3)
    M = P.mixer()
    mz, held = [], []
    while env.agents:
        act = pol.act(obs, infos)
        row = list(pol.last["slots"]).index(pol.index["uav_0"])
        mz.append((M @ pol.last["F_des"][row])[3])
        held.append(pol.saturated[pol.index["uav_0"]] != SAT_NONE)
        obs, _, _, _, infos = env.step(act)
    return np.array(mz), np.array(held)


def test_yaw_headroom_leaves_the_partner_of_a_stuck_motor_relaxed_hovers_torque():
    """The default headroom follows from its stated rule: a motor stuck at hover plus the headroom leaves its
    partner relaxed hover's torque bound (over the arm) below ``F_max``."""
    from agents.relaxed_hover import RelaxedHoverGains

    h = ISMCGains().yaw_headroom
    assert P.hover_thrust + h + RelaxedHoverGains().max_torque / P.arm_length <= P.max_thrust
    assert P.hover_thrust + (h + 0.1) + RelaxedHoverGains().max_torque / P.arm_length > P.max_thrust


def test_yaw_headroom_limits_the_yaw_torque_asked_and_holds_the_yaw_integrator():
    """``ISMCGains(yaw_headroom=h)``: no step asks a yaw torque above ``4 k_q h``, and the yaw integrator holds
    whenever the limit binds; unlimited (None), the same episode asks more than that (the leader's turns)."""
    limit = ISMCGains(yaw_headroom=0.5).yaw_torque_limit(P)
    assert limit == pytest.approx(4 * P.yaw_coefficient * 0.5)
    free, _ = _yaw_torques_asked(None)
    assert np.abs(free).max() > 1.5 * limit
    mz, held = _yaw_torques_asked(0.5)
    assert np.abs(mz).max() <= limit * (1 + 1e-9)
    binding = np.abs(mz) > limit * (1 - 1e-9)
    assert binding.sum() >= 5 and held[binding].all()
    assert ISMCGains(yaw_headroom=None).yaw_torque_limit(P) == math.inf
    with pytest.raises(swarm_env.ConfigError, match="ISMCGains.yaw_headroom"):
        ISMCGains(yaw_headroom=0.0)


def test_deprecated_argument_and_attribute_names_warn_and_still_work():
    """The gains arguments renamed to ``*_gains`` (and the names moved to other modules) keep working for one
    release, each with a DeprecationWarning; passing an old and a new name together is a TypeError."""
    import importlib

    from agents.compensation import compensate as compensate_new
    from agents.diagnosis import LAM_MIN
    from agents.outer_loop import FormationLoop
    from agents.pid import PIDCascade
    from agents.quad_model import rb_rates_one
    from agents.relaxed_hover import design

    env = swarm_env.parallel_env("paper_single_fault")
    sep, rh = agents.SeparationGains(enabled=False), agents.RelaxedHoverGains(enabled=False)
    with pytest.warns(DeprecationWarning, match="'separation' is deprecated, use 'separation_gains'"):
        pol = agents.make("smo_ftc", env, separation=sep)
    assert pol.separation_gains is sep
    with pytest.warns(DeprecationWarning, match="'relaxed_hover' is deprecated, use 'relaxed_hover_gains'"):
        pol = agents.make("nominal", env, relaxed_hover=rh)
    assert pol.relaxed_hover_gains is rh
    with pytest.warns(DeprecationWarning, match="attribute 'relaxed_hover' is deprecated"):
        assert pol.relaxed_hover is rh
    with pytest.warns(DeprecationWarning, match="attribute 'separation' is deprecated"):
        assert pol.separation is pol.separation_gains
    with pytest.raises(TypeError, match="got both 'separation'"):
        agents.make("smo_ftc", env, separation=sep, separation_gains=sep)
    pg = agents.PIDGains(pos_kp=(1.0, 1.0, 5.0))
    with pytest.warns(DeprecationWarning, match="'gains' is deprecated, use 'pid_gains'"):
        assert agents.make("pid", env, gains=pg).cascade.gains is pg
    with pytest.warns(DeprecationWarning, match="use 'pid_gains'"):
        assert PIDCascade(P, 0.02, 2, gains=pg).gains is pg
    og = agents.ObserverGains(a=5.0)
    with pytest.warns(DeprecationWarning, match="use 'observer_gains'"):
        assert QuadReducedOrderSMO(P, 0.02, gains=og).gains is og
    ig = ISMCGains(yaw_headroom=0.5)
    with pytest.warns(DeprecationWarning, match="use 'ismc_gains'"):
        assert IntegralSMC(P, 0.02, gains=ig).gains is ig
    fg = FormationGains(max_speed=0.5)
    with pytest.warns(DeprecationWarning, match="use 'formation_gains'"):
        assert FormationLoop(0.2, 0.02, gains=fg).gains is fg
    args = (np.array([0.3, -0.1]), np.zeros(2), 1.0, 0.0, 0.1, 0.0, 0.5, 0.0, 0.2)
    with pytest.warns(DeprecationWarning, match="use 'formation_gains'"):
        old = formation_law(*args, gains=fg)
    np.testing.assert_array_equal(old, formation_law(*args, formation_gains=fg))
    with pytest.warns(DeprecationWarning, match="use 'relaxed_hover_gains'"):
        spins, K = design(P, 0.02, gains=agents.RelaxedHoverGains(spin_step=1.0))
    np.testing.assert_array_equal(K, design(P, 0.02, relaxed_hover_gains=agents.RelaxedHoverGains(spin_step=1.0))[1])
    ftc, quad_observer = importlib.import_module("agents.ftc"), importlib.import_module("agents.quad_observer")
    with pytest.warns(DeprecationWarning, match=r"agents.ftc.compensate moved to agents.compensation"):
        assert ftc.compensate is compensate_new
    with pytest.warns(DeprecationWarning, match=r"agents.quad_observer.LAM_MIN moved to agents.diagnosis"):
        assert quad_observer.LAM_MIN == LAM_MIN
    assert quad_observer.rb_rates_one is rb_rates_one  # moved to agents.quad_model, still imported here
    with pytest.raises(AttributeError):
        quad_observer.no_such_name  # noqa: B018
    base, observation = importlib.import_module("agents.base"), importlib.import_module("agents.observation")
    for name in ("split_observation", "leader_message", "applied_thrust"):
        with pytest.warns(DeprecationWarning, match=rf"agents.base.{name} moved to agents.observation"):
            assert getattr(base, name) is getattr(observation, name)

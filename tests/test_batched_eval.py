"""baselines.batched_eval: paired batched evaluation, its metrics against hand-computed cases and against an
independent computation from the ParallelEnv's infos; agents.features."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _guards import HANG_GUARD_S

import agents
import swarm_env
from agents.features import FEATURE_DIM, VERSIONS, feature_dim, features
from baselines import batched_eval
from baselines.batched_eval import run_batch
from baselines.stats import mean_ci, paired_difference
from swarm_env.errors import ConfigError


def test_mean_ci_and_paired_difference():
    """The summaries' interval (the benchmark's bootstrap, baselines.stats): it holds the mean, narrows as
    1/sqrt(n), collapses for one value or no spread; the paired difference removes the variance both sides share."""
    m, lo, hi = mean_ci([1.0, 2.0, 3.0])
    assert m == 2.0 and 1.0 <= lo < 2.0 < hi <= 3.0  # within the sample's range
    rng = np.random.default_rng(1)

    def width(values):
        _, lo, hi = mean_ci(values)
        return hi - lo

    widths = [width(rng.normal(0.0, 1.0, n)) for n in (100, 400, 1600)]
    assert widths[0] > widths[1] > widths[2] and widths[0] / widths[2] == pytest.approx(4.0, rel=0.25)
    assert mean_ci([5.0]) == (5.0, 5.0, 5.0)
    assert all(math.isnan(v) for v in mean_ci([np.nan]))
    # pairing: a constant offset has a zero-width interval even though each side varies a lot
    a = np.array([1.0, 10.0, 100.0, np.nan])
    assert paired_difference(a + 0.5, a) == (0.5, 0.5, 0.5)
    shared = rng.normal(0.0, 10.0, 200)
    x, y = shared + 1.0 + rng.normal(0.0, 0.1, 200), shared + rng.normal(0.0, 0.1, 200)
    d, dlo, dhi = paired_difference(x, y)
    _, xlo, xhi = mean_ci(x)
    assert dlo < d < dhi and dlo > 0.9 and dhi < 1.1 and (dhi - dlo) < 0.05 * (xhi - xlo)
    with pytest.warns(DeprecationWarning, match="moved to baselines.stats.mean_ci"):
        assert batched_eval.mean_ci is mean_ci  # the old import path, for one release


def _reference_rmse(policy: str, scenario: str, seed: int, settle_s: float, **kw):
    """RMSE of ||(e_f, e_l)|| per follower for t >= settle_s from the ParallelEnv's infos (independent path)."""
    env = swarm_env.parallel_env(scenario, **kw)
    pol = agents.make(policy, env)
    obs, infos = env.reset(seed=seed)
    pol.reset(seed=seed)
    sq = {a: [] for a in env.possible_agents}
    while env.agents:
        obs, _, term, _, infos = env.step(pol.act({a: obs[a] for a in env.agents}, infos))
        for a, info in infos.items():
            if not term[a] and info["time_s"] >= settle_s:
                sq[a].append(info["formation_error"][0] ** 2 + info["formation_error"][1] ** 2)
    return [math.sqrt(np.mean(sq[a])) if sq[a] else math.nan for a in env.possible_agents]


def test_run_batch_matches_the_parallel_env_episode_by_episode():
    kw = dict(episode_seconds=12.0)
    res = run_batch("smo_ftc", "random_faults", episodes=3, seed=20, **kw)
    assert res.formation_rmse_m.shape == (3, 2) and res.agent_steps > 0
    for e in range(3):
        ref = _reference_rmse("smo_ftc", "random_faults", 20 + e, 5.0, **kw)
        np.testing.assert_allclose(res.formation_rmse_m[e], ref, rtol=1e-9)


def test_run_batch_crashes_faults_and_windows_after_the_first_onset():
    class MotorsOff:
        def reset(self, seed=None, slots=None):
            pass

        def act_array(self, obs, truth=None):
            return np.full((obs.shape[0], 4), -1.0, np.float32)

    off = run_batch(lambda v: MotorsOff(), "nominal", episodes=2, seed=0)
    assert off.crashed.all() and (off.crash_s < 1.0).all()
    assert (off.status == swarm_env.dynamics.STATUS_NAMES.index("ground_impact")).all()
    assert np.isnan(off.formation_rmse_m).all()  # crashed before the settling time: no samples
    assert off.summary()["crash_rate"][0] == 1.0
    # the paper's fault: the rear motor of uav_0 at 90 % from 35 s; post-fault windows only for that follower
    res = run_batch("oracle_ftc", "paper_single_fault", episodes=2, seed=0, episode_seconds=40.0)
    assert not res.crashed.any()
    assert res.faulty[:, 0].all() and not res.faulty[:, 1].any()
    np.testing.assert_allclose(res.onset_s[:, 0], 35.0)
    assert np.isfinite(res.after_first_onset_formation_rmse_m[:, 0]).all()
    assert np.isnan(res.after_first_onset_formation_rmse_m[:, 1]).all()
    per = res.per_episode()
    np.testing.assert_array_equal(
        per["after_first_onset_formation_rmse_m"], res.after_first_onset_formation_rmse_m[:, 0]
    )
    with pytest.warns(DeprecationWarning, match="use BatchResult.after_first_onset_height_rmse_m"):
        assert res.post_fault_height_rmse_m is res.after_first_onset_height_rmse_m


def test_the_rmse_after_the_first_onset_is_the_benchmarks_post_fault_rmse_for_one_onset():
    """One post-fault RMSE (docs/metrics.md): the benchmark's, per onset to the next onset or the end. The screen
    after the first onset to the end is the same number for a follower with one onset (the paper's single fault)
    and differs once a second onset splits the window (the dual fault)."""
    for scenario, same in (("paper_single_fault", True), ("paper_dual_fault", False)):
        res = run_batch("smo_ftc", scenario, episodes=1, seed=0, record=True)
        _, onsets = res.episode_metrics(0)
        per_onset = [o["formation_rmse_m"] for o in onsets if o["follower"] == 0]
        screen = float(res.after_first_onset_formation_rmse_m[0, 0])
        assert len(per_onset) == (1 if same else 2)
        assert (screen == pytest.approx(per_onset[0], rel=1e-5)) is same  # float32 series against float64 sums


def test_paired_episodes_are_identical_across_policies():
    """Same seed -> the same faults and disturbances whatever the policy does (drawn from the env's streams)."""
    a = run_batch("nominal", "random_faults", episodes=4, seed=7, episode_seconds=3.0)
    b = run_batch("pid", "random_faults", episodes=4, seed=7, episode_seconds=3.0)
    np.testing.assert_array_equal(a.onset_s, b.onset_s)
    np.testing.assert_array_equal(a.faulty, b.faulty)


def test_features_are_continuous_across_the_heading_wrap_and_frame_aligned():
    L = swarm_env.OBS_LAYOUT
    D = swarm_env.OBS_DIM
    obs = np.zeros((2, D))
    psi = L["attitude"].start + 2
    obs[:, psi] = [math.pi - 1e-4, -math.pi + 1e-4]  # the same heading, just either side of the wrap
    obs[:, L["leader_heading"]] = math.pi
    obs[:, L["velocity"].start : L["velocity"].start + 2] = [-1.0, 1e-4]  # along -x: forward when heading pi
    f = features(obs)
    assert f.shape == (2, FEATURE_DIM) and f.dtype == np.float32
    assert np.abs(f[0] - f[1]).max() < 1e-3  # the raw observations differ by 2 pi in the yaw entry
    assert f[0, 13] == pytest.approx(1.0, abs=1e-6) and abs(f[0, 14]) < 1e-3  # v_fwd = speed, v_lat = 0
    assert abs(f[0, 10]) < 2e-4  # heading error wrapped
    assert feature_dim(D + 8) == FEATURE_DIM + 8
    oracle = np.zeros((1, D + 8))
    oracle[0, D:] = np.arange(8)
    np.testing.assert_array_equal(features(oracle)[0, FEATURE_DIM:], np.arange(8))


def test_v2_features_are_the_tracking_errors_in_the_vehicles_yaw_frame():
    """v2 appends (e_f, e_l) in the yaw frame, the velocity relative to the rotating formation frame and r - w_L,
    each checked against its definition computed here independently (rotation matrices, a cross product)."""
    rng = np.random.default_rng(3)
    D = swarm_env.OBS_DIM
    obs = rng.normal(size=(64, D + 8))
    L = swarm_env.OBS_LAYOUT
    psi, psi_l = obs[:, L["attitude"].start + 2], obs[:, L["leader_heading"].start]
    w_l = obs[:, L["leader_turn_rate"].start]
    f = features(obs, "v2")
    assert f.shape == (64, VERSIONS["v2"] + 8) and feature_dim(D + 8, "v2") == f.shape[1]
    np.testing.assert_array_equal(f[:, : VERSIONS["v1"]], features(obs)[:, : VERSIONS["v1"]])
    np.testing.assert_array_equal(f[:, VERSIONS["v2"] :], obs[:, D:].astype(np.float32))

    def rot(a):  # columns: the frame's forward and left/lateral axes in the ground frame
        return np.stack([np.stack([np.cos(a), np.sin(a)], -1), np.stack([-np.sin(a), np.cos(a)], -1)], -1)

    leader_axes = np.stack(
        [np.stack([np.cos(psi_l), np.sin(psi_l)], -1), np.stack([np.sin(psi_l), -np.cos(psi_l)], -1)], -1
    )  # forward, left
    e_ground = np.einsum("kij,kj->ki", leader_axes, obs[:, L["formation_error"]][:, :2])
    yaw = rot(psi)
    np.testing.assert_allclose(f[:, 31:33], np.einsum("kji,kj->ki", yaw, e_ground), rtol=1e-5, atol=1e-5)
    r = obs[:, L["position"]][:, :2] - obs[:, L["leader_position"]][:, :2]
    v_frame = (
        obs[:, L["leader_velocity"]]
        + np.cross(np.stack([np.zeros(64), np.zeros(64), w_l], -1), np.pad(r, ((0, 0), (0, 1))))[:, :2]
    )
    v_rel = obs[:, L["velocity"]][:, :2] - v_frame
    np.testing.assert_allclose(f[:, 33:35], np.einsum("kji,kj->ki", yaw, v_rel), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(f[:, 35], obs[:, L["rates"].start + 2] - w_l, rtol=1e-5, atol=1e-5)
    # a vehicle carried round by the leader's in-place turn, in its slot, has zero relative velocity
    one = np.zeros((1, D))
    one[0, L["position"]] = [0.3, -0.4, -0.7]
    one[0, L["leader_turn_rate"]] = 0.8
    one[0, L["velocity"]][:2] = 0.8 * np.array([0.4, 0.3])
    assert np.abs(features(one, "v2")[0, 33:35]).max() < 1e-6 and np.abs(features(one)[0, 13:15]).max() > 0.3
    with pytest.raises(ConfigError, match="unknown feature version 'v9'"):
        features(obs, "v9")


def test_compare_cli_table_paired_differences_and_argument_errors(tmp_path, capsys):
    import json
    import subprocess
    import sys

    from baselines.compare import main

    out = tmp_path / "c.json"
    result = main(
        [
            "--policies",
            "smo_ftc",
            "nominal",
            "--scenarios",
            "severe_faults",
            "--episodes",
            "3",
            "--seed",
            "5",
            "--out",
            str(out),
        ]
    )
    text = capsys.readouterr().out
    assert "### severe_faults: 3 episodes, episodes 0..2 of the test split, seed 5" in text
    assert "| nominal - smo_ftc |" in text
    assert json.loads(out.read_text())["split"] == "test"
    saved = json.loads(out.read_text())
    per = saved["scenarios"]["severe_faults"]
    assert len(per["smo_ftc"]["per_episode"]["crash_rate"]) == 3
    assert result["scenarios"]["severe_faults"]["smo_ftc"]["vs_reference"]["crash_rate"] == (0.0, 0.0, 0.0)
    for args, message in (
        (["--policies", "smc"], "unknown policy 'smc'"),
        (["--policies", "smo_ftc", "--scenarios", "mars"], "unknown scenario 'mars'"),
        (["--policies", "ppo=/nonexistent/run"], "no run at /nonexistent/run"),
        (["--policies", "smo_ftc", "--out", str(tmp_path)], "is a folder"),
    ):
        res = subprocess.run(
            [sys.executable, "-m", "baselines.compare", *args], capture_output=True, text=True, timeout=HANG_GUARD_S
        )
        assert res.returncode == 2 and message in res.stderr, (args, res.stderr[-300:])


def test_compare_reports_the_seeds_of_one_recipe_and_their_mean(capsys):
    """``name=RUN_A,RUN_B``: each run flown as ``name[k]`` on the same episodes, then the recipe's row: the mean of
    the seeds' means with a t-interval across seeds (here one model twice: the interval collapses to the mean)."""
    from agents.learned import shipped_model
    from baselines.compare import main

    run = shipped_model("ppo")
    result = main(["--policies", "smo_ftc", f"ppo={run},{run}", "--scenarios", "nominal", "--episodes", "2"])
    per = result["scenarios"]["nominal"]
    assert per["ppo"]["seeds"] == ["ppo[0]", "ppo[1]"]
    one = per["ppo[0]"]["summary"]["formation_rmse_m"][0]
    assert per["ppo[1]"]["summary"]["formation_rmse_m"][0] == one
    assert per["ppo"]["summary"]["formation_rmse_m"] == (one, one, one)
    d = per["ppo[0]"]["vs_reference"]["formation_rmse_m"][0]
    assert per["ppo"]["vs_reference"]["formation_rmse_m"] == (d, d, d)
    assert "| **ppo** (2 seeds) - smo_ftc |" in capsys.readouterr().out


def test_v3_features_add_the_nearest_swarm_mate_by_its_definition():
    """v3 = v2 + the nearest other follower of the same env (groups), weighted by proximity w = max(0, 1 - d / R),
    in the vehicle's yaw frame; 0 without a swarm-mate (a row alone, or one beyond R)."""
    from agents.features import NEIGHBOUR_RANGE

    rng = np.random.default_rng(5)
    D = swarm_env.OBS_DIM
    L = swarm_env.OBS_LAYOUT
    obs = rng.normal(scale=0.5, size=(9, D))
    groups = np.array([0, 0, 0, 1, 1, 2, 3, 3, 1])  # three swarm-mates in env 0 and 1, env 2 alone, 3 far apart
    obs[7, L["position"]] = obs[6, L["position"]] + [3.0, 0.0, 0.0]
    f = features(obs, "v3", groups)
    assert f.shape == (9, VERSIONS["v3"]) and feature_dim(D, "v3") == VERSIONS["v3"]
    np.testing.assert_array_equal(f[:, :36], features(obs, "v2"))
    pos, vel = obs[:, L["position"]], obs[:, L["velocity"]]
    for i in range(9):
        mates = [j for j in range(9) if j != i and groups[j] == groups[i]]
        want = np.zeros(7)
        if mates:
            j = min(mates, key=lambda m: np.linalg.norm(pos[m] - pos[i]))
            w = max(0.0, 1.0 - np.linalg.norm(pos[j] - pos[i]) / NEIGHBOUR_RANGE)
            psi = obs[i, L["attitude"].start + 2]
            to_yaw = np.array([[np.cos(psi), np.sin(psi), 0], [-np.sin(psi), np.cos(psi), 0], [0, 0, 1]])
            want = np.r_[w * to_yaw @ (pos[j] - pos[i]), w * to_yaw @ (vel[j] - vel[i]), w]
        np.testing.assert_allclose(f[i, 36:], want, rtol=1e-5, atol=1e-6)
    assert not f[5, 36:].any() and not f[6, 36:].any()  # alone; 3 m from its only mate
    np.testing.assert_array_equal(features(obs[:1], "v3")[0, 36:], 0.0)  # no groups: no swarm-mates

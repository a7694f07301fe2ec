"""A warm start by imitation: DAgger (Ross, Gordon and Bagnell, AISTATS 2011) of an ``agents`` policy, before RL.

``baselines.train`` runs it when the config's ``[imitation]`` table names an ``expert`` (motors mode, PPO): the
model's policy (its mean action) is fitted by least squares to the expert's actions on the states the model
itself visits:

1. iteration 0 flies the expert and records ``(features, expert action)`` on every slot in an episode;
2. iteration ``i > 0`` flies, env by env, the expert with probability ``beta^i`` and the model otherwise, the
   expert acting in the loop on the same observations (its observer follows the flown episode, so its action is
   the label of each visited state); the data are aggregated. With ``expert_integrators = false`` (the default) the
   expert's integral states are cleared after each action (``Policy.clear_integrators``): where the network flies,
   the expert's corrections are never applied, so its integrators would integrate the network's errors open loop
   and wind up (``smo_ftc`` shadowing the PID cascade on ``nominal`` asks for a saturated motor in 30-50 % of its
   labels after 6 s, under 2 % with them cleared: ``tests/test_train.py``), and the labels would depend on a memory
   the network cannot hold. The expert flies (and labels) as a stateless law on its observation and estimates;
   ``smo_ftc`` flown so loses no follower on ``severe_faults`` (``docs/learning.md``);
3. after each iteration the policy is fitted to all the data (``epochs`` passes of Adam, mini-batches), the
   observation statistics of the run's ``VecNormalize`` set to the data's (so the RL phase starts from them).

The episodes are the training split's (``swarm_env.splits``), from envs of their own seeded with the run's seed:
the training scenario's and, with ``[imitation] scenarios``, each further scenario's on as many quadrotor slots,
flown side by side (a mixed formation's ground robot flies the expert and gives no sample).
A memoryless network on the observation cannot hold the expert's fault estimates (``[features] observer`` gives it
the observer's, ``agents.inputs``).
"""

from __future__ import annotations

import time

import numpy as np

IMITATION_KEYS = (
    "expert",
    "expert_integrators",
    "iterations",
    "steps",
    "num_envs",
    "epochs",
    "batch_size",
    "learning_rate",
    "beta",
    "critic_rollouts",
    "anchor_steps",
    "scenarios",
)
"""The keys of the ``[imitation]`` table (``baselines/configs/train.toml``)."""


FROZEN_COUNT = 1e12
"""The sample count the imitation's observation statistics are given (RL's updates then leave them in place)."""


def dagger(model, train_env, venvs, im: dict, spec, seed: int, log=print) -> dict:
    """Fit ``model``'s policy (SB3 PPO, motors mode) to the expert ``im["expert"]`` (an ``agents`` policy name) by
    DAgger on ``venvs``: ``swarm_env.vec_env`` s on the training split, staggered (closed here), the training
    scenario's first and then one per scenario of ``im["scenarios"]``.
    ``im`` is the ``[imitation]`` table, ``spec`` the run's inputs (:class:`agents.inputs.InputSpec`);
    ``train_env`` is the run's ``VecNormalize`` (its observation statistics are set to the data's). Every env flies
    the same iterations side by side; a ground robot's slots (a mixed formation's Qbot2) fly the expert throughout
    and give no sample (the network flies quadrotors' motors). Returns the record kept in the run's
    ``config.json`` (samples, environment steps, seconds, the losses) and the data."""
    import torch

    policy = model.policy
    device = policy.device
    norm = train_env.obs_rms
    streams = [_Stream(venv, im, spec, seed, k) for k, venv in enumerate(venvs)]
    X, Y, losses = [], [], []
    env_steps = 0
    t0 = time.perf_counter()

    def learner(f):
        with torch.no_grad():
            x = torch.as_tensor(train_env.normalize_obs(f), dtype=torch.float32, device=device)
            return policy.get_distribution(x).distribution.mean.cpu().numpy()

    params = [p for n, p in policy.named_parameters() if not n.startswith(("value_net", "mlp_extractor.value_net"))]
    optimizer = torch.optim.Adam(params, lr=im["learning_rate"])
    for it in range(im["iterations"]):
        beta = 1.0 if it == 0 else im["beta"] ** it
        for _ in range(im["steps"]):
            for st in streams:
                env_steps += st.step(it, beta, learner, X, Y)
        data_x, data_y = np.concatenate(X), np.concatenate(Y)
        # the data's statistics, held through RL: VecNormalize would move them with every rollout (exploring, the
        # policy visits other states), and the imitated network would see shifted inputs (measured: 38 % of the
        # followers lost after 10 rollouts instead of 0 on nominal); a count of 1e12 keeps them
        norm.mean, norm.var, norm.count = data_x.mean(axis=0), data_x.var(axis=0), FROZEN_COUNT
        xt = torch.as_tensor(train_env.normalize_obs(data_x), dtype=torch.float32, device=device)
        yt = torch.as_tensor(data_y, dtype=torch.float32, device=device)
        n = len(xt)
        gen = torch.Generator().manual_seed(int(seed) + it)
        for _ in range(im["epochs"]):
            perm = torch.randperm(n, generator=gen)
            for i in range(0, n, im["batch_size"]):
                b = perm[i : i + im["batch_size"]]
                loss = ((policy.get_distribution(xt[b]).distribution.mean - yt[b]) ** 2).mean()
                optimizer.zero_grad()
                loss.backward()
                optimizer.step()
        with torch.no_grad():
            full = float(((policy.get_distribution(xt).distribution.mean - yt) ** 2).mean())
        losses.append(full)
        log(f"imitation: iteration {it}, beta {beta:.3f}, {n} samples, mean squared error {full:.4f}")
    for st in streams:
        st.venv.close()
    record = {
        "expert": im["expert"],
        "iterations": im["iterations"],
        "samples": int(n),
        "env_steps": env_steps,
        "seconds": round(time.perf_counter() - t0, 1),
        "mse": [round(v, 5) for v in losses],
    }
    return record, (data_x, data_y)


def anchor_callback(model, train_env, data, im: dict):
    """The RL phase after the warm start (an SB3 callback): for the first ``critic_rollouts`` rollouts only the
    value function learns (the policy's gradients are zeroed: the critic starts untrained, and its first advantages
    would undo the imitation), then after every rollout ``anchor_steps`` mini-batches of the imitation loss on the
    DAgger data (Adam at a tenth of the imitation's ``learning_rate``, ``batch_size`` samples each) keep the policy
    near the expert where the reward does not pull it away (PPO and behaviour cloning alternating, as RL fine-tuning
    from demonstrations does)."""
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    x_raw, y = data
    policy = model.policy
    actor = [p for n, p in policy.named_parameters() if not n.startswith(("value_net", "mlp_extractor.value_net"))]

    class Anchor(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.rollouts = 0
            self.hooks = [p.register_hook(self._freeze) for p in actor] if im["critic_rollouts"] > 0 else []
            self.optimizer = torch.optim.Adam(actor, lr=im["learning_rate"] * 0.1)
            self.rng = np.random.default_rng(0xA2C)

        def _freeze(self, grad):
            return torch.zeros_like(grad) if self.rollouts <= im["critic_rollouts"] else grad

        def _on_step(self) -> bool:
            return True

        def _on_rollout_end(self) -> None:
            self.rollouts += 1  # the rollout whose update follows (1-based): frozen through critic_rollouts
            if self.rollouts <= im["critic_rollouts"]:
                return
            if self.hooks:
                for h in self.hooks:
                    h.remove()
                self.hooks = []
            if not im["anchor_steps"]:
                return
            for _ in range(im["anchor_steps"]):
                b = self.rng.integers(0, len(x_raw), im["batch_size"])
                xt = torch.as_tensor(train_env.normalize_obs(x_raw[b]), dtype=torch.float32, device=policy.device)
                yt = torch.as_tensor(y[b], dtype=torch.float32, device=policy.device)
                loss = ((policy.get_distribution(xt).distribution.mean - yt) ** 2).mean()
                self.optimizer.zero_grad()
                loss.backward()
                self.optimizer.step()

    return Anchor()


class _Stream:
    """One venv of the DAgger loop: its expert, the policy inputs, the current observation and the coin that picks,
    env by env, who flies (stream ``k`` draws from its own generator, so the training scenario's stream, ``k = 0``,
    flies the same episodes with the same choices whatever the other streams)."""

    def __init__(self, venv, im: dict, spec, seed: int, k: int) -> None:
        import agents
        from agents.inputs import PolicyInputs

        self.venv, self.im, self.N = venv, im, venv.num_followers
        self.inputs = PolicyInputs(spec, venv)
        venv.seed(seed)
        self.expert = agents.make(im["expert"], venv)
        self.obs = venv.reset()
        self.expert.reset(seed=seed)
        self.rng = np.random.default_rng([seed, 0xDA66E5] if k == 0 else [seed, 0xDA66E5, k])
        # slot e N + n is follower n of env e; all False but in a mixed formation
        self.ground = np.tile(np.asarray(venv.config.ground_followers, dtype=bool), venv.num_sim_envs)

    def step(self, it: int, beta: float, learner, X: list, Y: list) -> int:
        """One control step: label every slot, record the quadrotors' samples, fly; returns the agent-steps."""
        venv, expert, obs = self.venv, self.expert, self.obs
        active = venv.in_episode
        label = expert.act_array(obs, truth=_truth(venv) if expert.privileged else None)
        if not self.im["expert_integrators"]:
            expert.clear_integrators()  # a Markov expert: no windup where the network flies
        f = self.inputs(obs)
        keep = active & ~self.ground
        X.append(f[keep])
        Y.append(label[keep])
        if it == 0:
            action = label
        else:
            use = np.repeat(self.rng.random(venv.num_sim_envs) < beta, self.N) | self.ground
            action = np.where(use[:, None], label, np.clip(learner(f), -1.0, 1.0)).astype(np.float32)
        self.obs, _, _, _ = venv.step(action)
        started = np.flatnonzero(venv.episode_starts)  # envs that auto-reset: a new episode for the expert
        if started.size:
            expert.reset(slots=started)
            self.inputs.reset(started)
        return int(active.sum())


def _truth(venv) -> dict:
    f = venv.sim.fault_state()
    return {k: f[k].reshape(-1, 4) for k in ("effectiveness", "bias")}

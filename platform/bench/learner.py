"""``mp3rl bench learner``: each method's update per iteration at its paper preset beside its floors.

Per row (a method at one appendix-F preset), in the same run and interleaved round by round (the machine may be
shared: a slow spell then hits every column alike):

* **update**: ``Algorithm.update(batch)`` of mp3rl, the learner's whole update of one iteration;
* **plain**: a plain torch program of the same optimiser steps, networks and batch shapes, one thread: every
  minibatch gathered by advanced indexing, ``torch.distributions.Normal`` log-probabilities, one backward pass and
  one ``torch.optim.Adam`` step (torch's defaults) per loss, gradient clipping where the preset clips, the
  projection layer for TRPL and MP3, per-parameter Polyak averaging for SAC (:func:`plain_onpolicy`,
  :func:`plain_sac`);
* **floor**: the update's matrix-multiply FLOPs (forward and backward passes of every linear layer the update
  runs: :func:`update_flops`) over this machine's single-thread float32 matmul rate (:func:`matmul_rate`), i.e. the
  time of the arithmetic alone; the element-wise work (activations, the projection's d x d algebra) is left out,
  so the floor is a lower bound;
* **SB3**: Stable-Baselines3's ``train()`` on the same config (PPO: one rollout buffer of the preset's size; SAC:
  the preset's gradient steps on a filled replay buffer), where SB3 has the method and is installed (the ``peer``
  extra: ``pip install -e '.[peer]'``); ``n/a`` otherwise.

Times are this thread's CPU time (``time.thread_time``; torch on one thread), so that other processes on the
machine do not count; each cell is the median over ``--rounds``. The batch is synthetic with the task's spaces:
observations and rewards standard normal, actions sampled by the policy itself (so the old log-probabilities and
the ratios are the ones a real batch has), episodes of a fixed length. An update's cost depends on the batch's
shapes, not its values (no branch of an update reads the data), except the projection's, which iterates per
state.

Printed: the table, then ``FIGURE learner.<row>.update_over_plain``, ``.update_over_floor`` and, with SB3,
``.sb3_over_update`` per row. The goal (update <= 0.6 x plain) is the ratio ``update_over_plain``.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from mp3rl.platform.bench import figure

#: (row label, algorithm, task): each method at the preset of the task's table (appendix F)
CASES: tuple[tuple[str, str, str], ...] = (
    ("ppo-reacher5d", "ppo", "mp3rl/Reacher5d-v0"),
    ("trpl-reacher5d", "trpl", "mp3rl/Reacher5d-v0"),
    ("sac-reacher5d", "sac", "mp3rl/Reacher5d-v0"),
    ("mp3-box-pushing", "mp3", "mp3rl/BoxPushingDense-v0"),
    ("mp3-bb-reacher5d", "mp3-bb", "mp3rl/Reacher5d-v0"),
    ("mp3-metaworld-reach", "mp3", "mp3rl/MetaWorld-reach-v3"),
)
#: parallel envs of the synthetic on-policy batch (its columns; only the GAE loop's length depends on it)
NUM_ENVS = 16
#: episode length of the synthetic step-based batch (a time-limit truncation every this many decisions)
EPISODE_STEPS = 100


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mp3rl bench learner", description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=3, help="rounds of (update, plain, SB3) per row (3)")
    p.add_argument("--only", nargs="*", default=None, help="row labels to run (default: every row)")
    p.add_argument(
        "--quick",
        action="store_true",
        help="one epoch (on-policy) or 20 gradient steps (SAC) instead of the preset's: a smoke run",
    )
    return p


# ------------------------------------------------------------------------------------------------ the batch
def build(algorithm: str, task: str, quick: bool, seed: int = 0):
    """``(resolved, algorithm instance)`` at the preset; SAC starts learning at once (``learning_starts: 0``) so
    that every update runs its gradient steps; ``quick`` cuts epochs / gradient steps."""
    from mp3rl.platform import algorithm_catalog

    overrides: dict[str, Any] = {}
    if algorithm == "sac":
        overrides["learning_starts"] = 0
        if quick:
            overrides["updates_per_iteration"] = 20
    elif quick:
        overrides["epochs"] = 1
        overrides["epochs_critic"] = 1
    resolved = algorithm_catalog.resolve(algorithm, task, overrides)
    return resolved, resolved.build(seed)


def synthetic_batch(algo, rng: np.random.Generator):
    """A :class:`~mp3rl.algorithms.base.Transitions` of ``algo.samples_per_iteration`` decisions with the
    algorithm's spaces (module docstring); black-box batches have one decision per env column."""
    from mp3rl.algorithms.base import SampleKind, Transitions

    kind = algo.sample_kind
    n = int(algo.samples_per_iteration)
    envs = n if kind is SampleKind.EPISODES else min(NUM_ENVS, n)
    steps = max(1, n // envs)
    obs = rng.standard_normal((steps, envs, algo.obs_dim))
    actions, info = algo.make_policy().act(obs.reshape(steps * envs, -1))
    truncated = np.zeros((steps, envs), bool)
    truncated[EPISODE_STEPS - 1 :: EPISODE_STEPS] = True
    if kind is not SampleKind.STEPS:
        truncated[-1] = True
    return Transitions(
        obs=obs,
        actions=actions.reshape(steps, envs, -1),
        rewards=rng.standard_normal((steps, envs)),
        next_obs=rng.standard_normal((steps, envs, algo.obs_dim)),
        terminated=np.zeros((steps, envs), bool),
        truncated=truncated,
        lengths=np.ones((steps, envs), np.int64),
        policy_info={k: v.reshape(steps, envs, *v.shape[1:]) for k, v in info.items()},
    )


# ------------------------------------------------------------------------------------------ the plain loops
def _plain_mlp(net):
    """A copy of one of mp3rl's ``mlp`` networks: an ``nn.Sequential`` of plain ``nn.Linear`` and activation
    modules, called as a module."""
    import copy

    return copy.deepcopy(net)


def plain_onpolicy(algo, batch) -> Callable[[], None]:
    """A plain torch update of an on-policy method with the shapes of ``algo``'s (module docstring): returns the
    function that runs one iteration's epochs over the batch."""
    import torch
    from torch.distributions import MultivariateNormal, Normal

    c = algo.config
    full = algo.policy.full  # MP3's full covariance: a shared Cholesky factor, MultivariateNormal(scale_tril=.)
    mean_net = _plain_mlp(algo.policy.mean_net)
    scale0 = algo.policy(torch.zeros(1, algo.obs_dim))[1][0].detach()
    scale_param = torch.nn.Parameter(scale0.clone() if full else torch.log(scale0))
    critic = _plain_mlp(algo.critic.net)
    policy_params = [*mean_net.parameters(), scale_param]

    def gaussian(mean):
        """(distribution, scale [B, d] std or [B, d, d] Cholesky factor) of the plain policy."""
        if full:
            scale = torch.tril(scale_param).expand(*mean.shape, mean.shape[-1])
            return MultivariateNormal(mean, scale_tril=scale), scale
        scale = scale_param.exp().expand_as(mean)
        return Normal(mean, scale), scale

    def log_prob(dist, x):
        return dist.log_prob(x) if full else dist.log_prob(x).sum(-1)

    policy_opt = torch.optim.Adam(policy_params, lr=c.lr)
    critic_opt = torch.optim.Adam(critic.parameters(), lr=c.lr_critic)
    projection = getattr(algo, "projection", None)
    n = batch.rewards.size
    obs = torch.as_tensor(batch.obs.reshape(n, -1), dtype=torch.float32)
    actions = torch.as_tensor(batch.actions.reshape(n, -1), dtype=torch.float32)
    with torch.no_grad():
        old_mean = mean_net(obs)
        old_dist, old_std = gaussian(old_mean)
        old_logp = log_prob(old_dist, actions)
        old_values = critic(obs).squeeze(-1)
    data = {
        "obs": obs,
        "actions": actions,
        "old_mean": old_mean,
        "old_std": old_std.contiguous(),
        "old_logp": old_logp,
        "adv": torch.randn(n),
        "returns": torch.randn(n),
        "old_values": old_values,
    }
    clip_norm = c.max_grad_norm
    ratio_clip = getattr(c, "ratio_clip", None)
    critic_clip = getattr(c, "critic_clip", None)

    def policy_step(mb) -> None:
        mean = mean_net(mb["obs"])
        dist, std = gaussian(mean)
        if projection is None:  # PPO's clipped ratio
            ratio = torch.exp(log_prob(dist, mb["actions"]) - mb["old_logp"])
            surrogate = torch.min(ratio * mb["adv"], ratio.clamp(1 - ratio_clip, 1 + ratio_clip) * mb["adv"])
            entropy = dist.entropy() if full else dist.entropy().sum(-1)
            loss = -surrogate.mean() - c.entropy_coef * entropy.mean()
        else:  # TRPL / MP3: the projected policy's ratio plus the trust-region loss
            proj_mean, proj_std = projection(mean, std[:1], mb["old_mean"], mb["old_std"][:1])
            proj_std = proj_std.expand_as(std)
            proj_dist = MultivariateNormal(proj_mean, scale_tril=proj_std) if full else Normal(proj_mean, proj_std)
            ratio = torch.exp(log_prob(proj_dist, mb["actions"]) - mb["old_logp"])
            loss = -(ratio * mb["adv"]).mean() + projection.trust_region_loss(
                mean, std, proj_mean, proj_std, include_cov=False
            )
        policy_opt.zero_grad()
        loss.backward()
        if clip_norm is not None:
            torch.nn.utils.clip_grad_norm_(policy_params, clip_norm)
        policy_opt.step()

    def critic_step(mb) -> None:
        values = critic(mb["obs"]).squeeze(-1)
        loss = (values - mb["returns"]) ** 2
        if critic_clip is not None:
            clipped = mb["old_values"] + (values - mb["old_values"]).clamp(-critic_clip, critic_clip)
            loss = torch.max(loss, (clipped - mb["returns"]) ** 2)
        critic_opt.zero_grad()
        loss.mean().backward()
        if clip_norm is not None:
            torch.nn.utils.clip_grad_norm_(critic.parameters(), clip_norm)
        critic_opt.step()

    def update() -> None:
        with torch.no_grad():  # the iteration's evaluations on the whole batch: old policy, values, next values
            mean_net(obs)
            if c.use_critic:
                critic(obs), critic(obs)
        for epoch in range(max(c.epochs, c.epochs_critic if c.use_critic else 0)):
            for index in torch.randperm(n).chunk(c.num_minibatches):
                mb = {k: v[index] for k, v in data.items()}
                if epoch < c.epochs:
                    policy_step(mb)
                if c.use_critic and epoch < c.epochs_critic:
                    critic_step(mb)

    return update


def plain_sac(algo) -> Callable[[], None]:
    """A plain torch SAC update (``updates_per_iteration`` gradient steps) with ``algo``'s networks and shapes, on a
    replay buffer of ``num_samples`` random transitions (module docstring)."""
    import copy

    import torch
    from torch.distributions import Normal

    c = algo.config
    policy = copy.deepcopy(algo.policy)
    qs = [copy.deepcopy(q.net) for q in algo.q]
    targets = [copy.deepcopy(q).requires_grad_(False) for q in qs]
    log_alpha = torch.zeros((), requires_grad=True)
    pi_opt = torch.optim.Adam(policy.parameters(), lr=c.lr)
    q_opt = torch.optim.Adam([p for q in qs for p in q.parameters()], lr=c.lr_critic)
    alpha_opt = torch.optim.Adam([log_alpha], lr=c.lr_critic)
    size, b = int(c.num_samples), int(c.batch_size)
    buffer = {
        "obs": torch.randn(size, algo.obs_dim),
        "actions": torch.rand(size, algo.act_dim) * 2 - 1,
        "rewards": torch.randn(size),
        "next_obs": torch.randn(size, algo.obs_dim),
        "terminated": torch.zeros(size),
    }

    def sample(obs):
        mean, std = policy(obs)
        u = Normal(mean, std).rsample()
        logp = Normal(mean, std).log_prob(u).sum(-1)
        logp = logp - (2 * (math.log(2.0) - u - torch.nn.functional.softplus(-2 * u))).sum(-1)
        return torch.tanh(u), logp

    def update() -> None:
        for _ in range(c.updates_per_iteration):
            index = torch.randint(0, size, (b,))
            mb = {k: v[index] for k, v in buffer.items()}
            alpha = log_alpha.exp().detach()
            with torch.no_grad():
                next_a, next_logp = sample(mb["next_obs"])
                next_in = torch.cat([mb["next_obs"], next_a], -1)
                next_q = torch.min(*(t(next_in).squeeze(-1) for t in targets))
                y = mb["rewards"] + c.gamma * (1 - mb["terminated"]) * (next_q - alpha * next_logp)
            q_in = torch.cat([mb["obs"], mb["actions"]], -1)
            q_loss = sum(((q(q_in).squeeze(-1) - y) ** 2).mean() for q in qs)
            q_opt.zero_grad()
            q_loss.backward()
            q_opt.step()
            a, logp = sample(mb["obs"])
            pi_in = torch.cat([mb["obs"], a], -1)
            pi_loss = (alpha * logp - torch.min(*(q(pi_in).squeeze(-1) for q in qs))).mean()
            pi_opt.zero_grad()
            pi_loss.backward()
            pi_opt.step()
            alpha_loss = -(log_alpha * (logp.detach() + algo.target_entropy)).mean()
            alpha_opt.zero_grad()
            alpha_loss.backward()
            alpha_opt.step()
            with torch.no_grad():
                for q, t in zip(qs, targets):
                    for p, pt in zip(q.parameters(), t.parameters()):
                        pt.mul_(1 - c.polyak).add_(c.polyak * p)
            q_loss.item(), pi_loss.item(), alpha_loss.item()  # the logged values, one sync each

    return update


# ------------------------------------------------------------------------------------------------- the floor
def _linears(module) -> list[tuple[int, int]]:
    """``(in, out)`` of every ``nn.Linear`` in ``module``, in order."""
    import torch

    return [(m.in_features, m.out_features) for m in module.modules() if isinstance(m, torch.nn.Linear)]


def mlp_flops(layers: list[tuple[int, int]], rows: int, backward: str) -> float:
    """Matmul FLOPs of ``rows`` inputs through linear ``layers``: forward 2 r i o per layer; ``backward="full"``
    adds the weight gradient (2 r i o) and the input gradient (2 r i o, not for the first layer); ``"input"`` only
    the input gradients (every layer, the first included: the gradient reaches the input); ``"none"``: none."""
    total = 0.0
    for j, (i, o) in enumerate(layers):
        total += 2.0 * rows * i * o
        if backward == "full":
            total += 2.0 * rows * i * o * (2 if j else 1)
        elif backward == "input":
            total += 2.0 * rows * i * o
    return total


def update_flops(algo, batch_decisions: int) -> float:
    """The matmul FLOPs of one ``algo.update`` at its config (module docstring, "floor")."""
    c = algo.config
    policy = _linears(algo.policy)
    if algo.name == "sac":
        q = _linears(algo.q[0])
        b = c.batch_size
        per_step = (
            mlp_flops(policy, b, "none")
            + 2 * mlp_flops(q, b, "none")  # target: pi(s'), both target critics
            + 2 * mlp_flops(q, b, "full")  # critic loss
            + mlp_flops(policy, b, "full")
            + 2 * mlp_flops(q, b, "input")  # policy loss through both critics
        )
        return per_step * c.updates_per_iteration
    critic = _linears(algo.critic) if c.use_critic else []
    n = batch_decisions
    total = 2 * mlp_flops(policy, n, "none") + 2 * mlp_flops(critic, n, "none")  # old / final policy, V(s), V(s')
    total += c.epochs * mlp_flops(policy, n, "full")  # every epoch's minibatches cover the batch once
    if c.use_critic:
        total += c.epochs_critic * mlp_flops(critic, n, "full")
    return total


def matmul_rate(seconds: float = 0.5) -> float:
    """This machine's single-thread float32 matmul rate, FLOP/s of this thread's CPU time: the best of repeated
    512 x 512 products (one torch thread)."""
    import torch

    a, b = torch.randn(512, 512), torch.randn(512, 512)
    best = 0.0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        t = time.thread_time()
        for _ in range(8):
            torch.mm(a, b)
        elapsed = time.thread_time() - t
        if elapsed > 0:
            best = max(best, 8 * 2.0 * 512**3 / elapsed)
    return best


# ---------------------------------------------------------------------------------------------------- SB3
def sb3_train(algorithm: str, task: str, config: Any) -> Callable[[], None] | None:
    """SB3's ``train()`` of ``algorithm`` on ``config`` (:func:`mp3rl.platform.bench.peer.sb3_arguments`), its
    buffer filled once; ``None`` if SB3 has no such method or is not installed."""
    if algorithm not in ("ppo", "sac"):
        return None
    try:
        import stable_baselines3 as sb3
        from stable_baselines3.common.env_util import make_vec_env
        from stable_baselines3.common.vec_env import VecNormalize
    except ImportError:
        return None
    from mp3rl.algorithms.sampling import make_env
    from mp3rl.platform.bench.peer import sb3_arguments

    num_envs = NUM_ENVS if algorithm == "ppo" else 1
    setup = sb3_arguments(algorithm, config, num_envs)
    venv = make_vec_env(lambda: make_env(task, {}), n_envs=num_envs, seed=0)
    if setup.vec_normalize is not None:
        venv = VecNormalize(venv, **setup.vec_normalize)
    kwargs = dict(setup.kwargs)
    if algorithm == "sac":
        kwargs["learning_starts"] = 0
    model = (sb3.PPO if algorithm == "ppo" else sb3.SAC)("MlpPolicy", venv, seed=0, device="cpu", **kwargs)
    _, callback = model._setup_learn(total_timesteps=10**9)
    if algorithm == "ppo":
        callback.on_training_start(locals(), globals())
        model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=model.n_steps)
        return model.train
    rng = np.random.default_rng(0)
    shape_o, shape_a = venv.observation_space.shape, venv.action_space.shape
    for _ in range(int(config.num_samples)):
        model.replay_buffer.add(
            rng.standard_normal((1, *shape_o)).astype(np.float32),
            rng.standard_normal((1, *shape_o)).astype(np.float32),
            rng.uniform(-1, 1, (1, *shape_a)).astype(np.float32),
            rng.standard_normal(1).astype(np.float32),
            np.zeros(1, bool),
            [{}],
        )
    return lambda: model.train(gradient_steps=int(config.updates_per_iteration), batch_size=int(config.batch_size))


# ------------------------------------------------------------------------------------------------ the table
@dataclass
class Row:
    """One row: CPU seconds per iteration (medians over the rounds) and the floor."""

    label: str
    update_s: float
    plain_s: float
    floor_s: float
    sb3_s: float | None
    flops: float


def _median_cpu(fn: Callable[[], Any], samples: list[float]) -> None:
    start = time.thread_time()
    fn()
    samples.append(time.thread_time() - start)


def run_row(label: str, algorithm: str, task: str, rounds: int, quick: bool, rate: float) -> Row:
    """Warm-up call of each column, then ``rounds`` rounds of (update, plain, SB3) in turn."""
    resolved, algo = build(algorithm, task, quick)
    batch = synthetic_batch(algo, np.random.default_rng(0))
    columns: dict[str, Callable[[], Any]] = {"update": lambda: algo.update(batch)}
    columns["plain"] = plain_sac(algo) if algorithm == "sac" else plain_onpolicy(algo, batch)
    sb3 = sb3_train(algorithm, task, resolved.config)
    if sb3 is not None:
        columns["sb3"] = sb3
    for fn in columns.values():
        fn()
    samples: dict[str, list[float]] = {name: [] for name in columns}
    for _ in range(rounds):
        for name, fn in columns.items():
            _median_cpu(fn, samples[name])
    flops = update_flops(algo, batch.rewards.size)
    median = {name: float(np.median(s)) for name, s in samples.items()}
    return Row(label, median["update"], median["plain"], flops / rate, median.get("sb3"), flops)


def format_rows(rows: list[Row]) -> str:
    """The table: CPU ms per iteration of each column and the ratios (``n/a``: no SB3 column)."""
    head = f"{'row':<22} {'update ms':>10} {'plain ms':>10} {'floor ms':>10} {'SB3 ms':>10} {'upd/plain':>9} "
    head += f"{'upd/floor':>9} {'SB3/upd':>8}"
    lines = [head]
    for r in rows:
        sb3 = f"{r.sb3_s * 1e3:10.1f}" if r.sb3_s is not None else f"{'n/a':>10}"
        sb3_ratio = f"{r.sb3_s / r.update_s:8.2f}" if r.sb3_s is not None else f"{'n/a':>8}"
        lines.append(
            f"{r.label:<22} {r.update_s * 1e3:10.1f} {r.plain_s * 1e3:10.1f} {r.floor_s * 1e3:10.3f} {sb3} "
            f"{r.update_s / r.plain_s:9.2f} {r.update_s / r.floor_s:9.1f} {sb3_ratio}"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.rounds < 1:
        raise SystemExit("mp3rl bench learner: --rounds must be >= 1")
    cases = [case for case in CASES if args.only is None or case[0] in args.only]
    unknown = sorted(set(args.only or ()) - {case[0] for case in CASES})
    if unknown:
        raise SystemExit(f"mp3rl bench learner: --only: unknown rows {unknown}; known: {[c[0] for c in CASES]}")
    import torch

    torch.set_num_threads(1)
    rate = matmul_rate()
    try:
        import stable_baselines3  # noqa: F401

        sb3_note = "SB3: stable-baselines3 " + stable_baselines3.__version__
    except ImportError:
        sb3_note = "SB3: n/a, stable-baselines3 is not installed (pip install -e '.[peer]')"
    print(f"single-thread float32 matmul rate: {rate / 1e9:.1f} GFLOP/s; {sb3_note}", flush=True)
    print(f"CPU ms per iteration of this thread (one torch thread), median of {args.rounds} round(s)", flush=True)
    rows = []
    print(format_rows([]), flush=True)
    for label, algorithm, task in cases:  # one line per row as it finishes, then the whole table
        rows.append(run_row(label, algorithm, task, args.rounds, args.quick, rate))
        print(format_rows(rows[-1:]).splitlines()[-1], flush=True)
    print()
    print(format_rows(rows))
    for r in rows:
        figure(f"learner.{r.label}.update_over_plain", r.update_s / r.plain_s, "ratio")
        figure(f"learner.{r.label}.update_over_floor", r.update_s / r.floor_s, "ratio")
        if r.sb3_s is not None:
            figure(f"learner.{r.label}.sb3_over_update", r.sb3_s / r.update_s, "ratio")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())

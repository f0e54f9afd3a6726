"""A tiny test task and a tiny learning algorithm, plugged into the platform via ``MP3RL_ALGORITHM_PLUGINS``.

Independent of the real algorithms so that the platform's fault tests (raise at an update, NaN, slow env steps for
killing an actor mid-sample) can inject faults without touching package code.

Task ``mp3rl/PlatformTestLine-v0``: a point on a line moves towards a goal. obs = [position, goal], action in
[-1, 1] moves the point by 0.1 * action per step, reward = -|position - goal|, 20 steps, success if the final
distance is below 0.1. ``decision_steps`` > 1 holds each action for that many steps (a "segment"; info reports
``segment_length``), ``decision_steps = 20`` executes the whole episode in one decision (the black-box case).

Algorithm ``test-linear`` (kinds ``steps`` / ``segments`` / ``episodes`` via config): a linear Gaussian policy
trained by REINFORCE with a mean baseline and Adam; fault knobs in the config.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch

from mp3rl.algorithms.base import Algorithm, SampleKind, Transitions
from mp3rl.algorithms.config import ConfigError
from mp3rl.envs.registry import TaskSpec, register_task

TASK = "mp3rl/PlatformTestLine-v0"
HORIZON = 20


def note_time(timeline_dir: str, what: str) -> None:
    """Append ``what <pid> <time.time()>`` to ``timeline_dir/timeline`` (when given): what happened when, in which
    process, for the tests of the platform's start order."""
    if timeline_dir:
        with open(Path(timeline_dir) / "timeline", "a") as f:
            f.write(f"{what} {os.getpid()} {time.time():.6f}\n")


class LineEnv(gym.Env):
    def __init__(self, decision_steps: int = 1, step_sleep_s: float = 0.0, timeline_dir: str = ""):
        self.decision_steps, self.step_sleep_s = decision_steps, step_sleep_s
        self.timeline_dir = timeline_dir
        note_time(timeline_dir, "env_built")
        self.observation_space = gym.spaces.Box(-2.0, 2.0, (2,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float64)
        self.t = 0
        self.seed_of_episode = None

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is not None:
            note_time(self.timeline_dir, f"reset_{seed}")
        self.seed_of_episode = seed
        self.t, self.pos = 0, 0.0
        self.goal = float(self.np_random.uniform(-1.0, 1.0))
        return np.array([self.pos, self.goal]), {}

    def step(self, action):
        reward, steps = 0.0, 0
        a = float(np.clip(np.asarray(action).reshape(-1)[0], -1.0, 1.0))
        while steps < self.decision_steps and self.t < HORIZON:
            if self.step_sleep_s:
                time.sleep(self.step_sleep_s)
            self.pos += 0.1 * a
            self.t += 1
            steps += 1
            reward -= abs(self.pos - self.goal)
        dist = abs(self.pos - self.goal)
        info = {"segment_length": steps, "success": bool(dist < 0.1)}
        truncated = self.t >= HORIZON
        if truncated and self.seed_of_episode is not None:
            note_time(self.timeline_dir, f"end_{self.seed_of_episode}")
        if truncated:
            info["episode_metrics"] = {"final_distance": dist}
        return np.array([self.pos, self.goal]), reward, False, truncated, info


register_task(TaskSpec(env_id=TASK, entry_point=LineEnv, max_episode_steps=HORIZON, group="test"))


@dataclass
class LinearConfig:
    num_samples: int = 40
    sample_kind: str = "steps"
    decision_steps: int = 1
    learning_rate: float = 0.05
    step_sleep_s: float = 0.0
    fail_at_update: int | None = None  # raise RuntimeError at this update number ...
    fail_times: int = 1  # ... on this many attempts (counted in files under fail_marker_dir)
    fail_marker_dir: str = ""
    nan_at_update: int | None = None  # report a NaN loss at this update number (every attempt)
    # with the injected failure, damage this trial's checkpoints under the sweep's Tune folder checkpoint_root:
    # "truncate-newest" (the newest state file cut to half its bytes) or "garbage-all" (every one random bytes)
    corrupt_checkpoints: str = ""
    checkpoint_root: str = ""
    build_sleep_s: float = 0.0  # the algorithm's constructor takes this long (a slow learner start) ...
    timeline_dir: str = ""  # ... and notes when it is done, and each env when it is built (note_time)
    update_sleep_s: float = 0.0  # each update takes this long more (noted as update_start / update_end)


class LinearPolicy:
    def __init__(self, obs_dim: int, act_dim: int, seed: int):
        self.w = np.zeros((act_dim, obs_dim))
        self.b = np.zeros(act_dim)
        self.log_std = np.zeros(act_dim)
        self.rng = np.random.default_rng(seed)

    def act(self, obs, *, deterministic=False, episode_start=None, sample_index=None):
        mean = obs @ self.w.T + self.b
        noise = np.zeros_like(mean) if deterministic else self.rng.standard_normal(mean.shape)
        return mean + np.exp(self.log_std) * noise, {"mean": mean}

    def seed(self, seed):
        self.rng = np.random.default_rng(seed)

    def load_weights(self, weights):
        self.w, self.b, self.log_std = (np.array(x) for x in weights)


class LinearAlgorithm(Algorithm):
    name = "test-linear"
    sample_kind: ClassVar[SampleKind] = SampleKind.STEPS

    def __init__(self, obs_space, action_space, config: LinearConfig, seed: int):
        self.config, self.seed = config, seed
        torch.manual_seed(seed)
        self.obs_dim, self.act_dim = obs_space.shape[0], action_space.shape[0]
        self.w = torch.zeros(self.act_dim, self.obs_dim, requires_grad=True)
        self.b = torch.zeros(self.act_dim, requires_grad=True)
        self.log_std = torch.full((self.act_dim,), -0.5, requires_grad=True)
        self.opt = torch.optim.Adam([self.w, self.b, self.log_std], lr=config.learning_rate)
        self.obs_mean = np.zeros(self.obs_dim)  # a "normaliser" statistic, checkpointed
        self.updates = 0
        self.rng = np.random.default_rng(seed)
        if config.build_sleep_s:
            time.sleep(config.build_sleep_s)
        note_time(config.timeline_dir, "learner_built")

    @property
    def samples_per_iteration(self) -> int:
        return self.config.num_samples

    def make_policy(self):
        return LinearPolicy(self.obs_dim, self.act_dim, int(self.rng.integers(2**31)))

    def policy_weights(self):
        return [self.w.detach().numpy().copy(), self.b.detach().numpy().copy(), self.log_std.detach().numpy().copy()]

    def _maybe_fail(self) -> None:
        c = self.config
        if c.fail_at_update is not None and self.updates == c.fail_at_update:
            marker_dir = Path(c.fail_marker_dir)
            marker_dir.mkdir(parents=True, exist_ok=True)
            done = len(list(marker_dir.glob("failed-*")))
            if done < c.fail_times:
                (marker_dir / f"failed-{done}-{os.getpid()}").write_text(str(self.updates))
                if c.corrupt_checkpoints:
                    self._corrupt_checkpoints()
                raise RuntimeError(f"injected failure at update {self.updates}")

    def _corrupt_checkpoints(self) -> None:
        """Damage this trial's checkpoints. They are found by their content (the trial spec in each state file names
        this trial's unique ``fail_marker_dir``), not by Tune's ``params.json``, whose copy into the storage folder
        the driver makes on its own schedule; the wait covers a checkpoint still being persisted."""
        import time

        import torch

        c = self.config

        def own_files() -> list[Path]:
            found = []
            for f in sorted(Path(c.checkpoint_root).glob("*/checkpoint_*/trial_state.pt")):
                try:
                    state = torch.load(f, map_location="cpu", weights_only=False)
                except Exception:  # another trial's damaged file, or one being written
                    continue
                if isinstance(state, dict) and c.fail_marker_dir in str(state.get("trial", {}).get("overrides")):
                    found.append(f)
            return found

        deadline = time.monotonic() + 60.0
        files = own_files()
        while len(files) < 2 and time.monotonic() < deadline:
            time.sleep(0.5)
            files = own_files()
        if len(files) < 2:
            listing = sorted(str(f.relative_to(c.checkpoint_root)) for f in Path(c.checkpoint_root).rglob("*"))
            raise AssertionError(
                f"the test needs two checkpoints of this trial; found {files}; under the root: {listing}"
            )
        if c.corrupt_checkpoints == "truncate-newest":
            data = files[-1].read_bytes()
            files[-1].write_bytes(data[: len(data) // 2])
        elif c.corrupt_checkpoints == "garbage-all":
            for f in files:
                f.write_bytes(np.random.default_rng(0).bytes(4096))
        else:
            raise ValueError(f"corrupt_checkpoints {c.corrupt_checkpoints!r}")

    def update(self, batch: Transitions) -> dict[str, float]:
        self.updates += 1
        note_time(self.config.timeline_dir, f"update_start_{self.updates}")
        if self.config.update_sleep_s:
            time.sleep(self.config.update_sleep_s)
        note_time(self.config.timeline_dir, f"update_end_{self.updates}")
        self._maybe_fail()
        obs = torch.as_tensor(batch.obs.reshape(-1, self.obs_dim), dtype=torch.float32)
        act = torch.as_tensor(batch.actions.reshape(-1, self.act_dim), dtype=torch.float32)
        adv = torch.as_tensor(batch.rewards.reshape(-1), dtype=torch.float32)
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        mean = obs @ self.w.T + self.b
        dist = torch.distributions.Normal(mean, self.log_std.exp())
        loss = -(dist.log_prob(act).sum(-1) * adv).mean()
        self.opt.zero_grad()
        loss.backward()
        self.opt.step()
        self.obs_mean = 0.9 * self.obs_mean + 0.1 * batch.obs.reshape(-1, self.obs_dim).mean(0)
        value = float("nan") if self.config.nan_at_update == self.updates else float(loss.item())
        return {"loss/policy": value, "train/updates": float(self.updates)}

    def state_dict(self) -> dict[str, Any]:
        return {
            "w": self.w.detach().clone(),
            "b": self.b.detach().clone(),
            "log_std": self.log_std.detach().clone(),
            "opt": self.opt.state_dict(),
            "obs_mean": self.obs_mean.copy(),
            "updates": self.updates,
            "rng": self.rng.bit_generator.state,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        with torch.no_grad():
            self.w.copy_(state["w"])
            self.b.copy_(state["b"])
            self.log_std.copy_(state["log_std"])
        self.opt.load_state_dict(state["opt"])
        self.obs_mean = state["obs_mean"].copy()
        self.updates = state["updates"]
        self.rng.bit_generator.state = state["rng"]


class _Episodes(LinearAlgorithm):
    sample_kind = SampleKind.EPISODES


class _Segments(LinearAlgorithm):
    sample_kind = SampleKind.SEGMENTS


class LinearProvider:
    def resolve_config(self, task_id: str, overrides: dict[str, Any]) -> LinearConfig:
        known = {f.name for f in fields(LinearConfig)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ConfigError(f"unknown key(s) {unknown}; allowed: {sorted(known)}", (unknown[0],))
        config = LinearConfig(**overrides)
        if config.sample_kind not in ("steps", "segments", "episodes"):
            raise ConfigError(
                f"sample_kind {config.sample_kind!r}; allowed: steps, segments, episodes", ("sample_kind",)
            )
        if config.num_samples < 1:
            raise ConfigError(f"num_samples must be >= 1, got {config.num_samples}", ("num_samples",))
        return config

    def env_kwargs(self, config: LinearConfig) -> dict[str, Any]:
        steps = HORIZON if config.sample_kind == "episodes" else config.decision_steps
        kwargs: dict[str, Any] = {"decision_steps": steps, "step_sleep_s": config.step_sleep_s}
        if config.timeline_dir:
            kwargs["timeline_dir"] = config.timeline_dir
        return kwargs

    def make_algorithm(self, obs_space, action_space, config: LinearConfig, seed: int):
        cls = {"steps": LinearAlgorithm, "episodes": _Episodes, "segments": _Segments}[config.sample_kind]
        return cls(obs_space, action_space, config, seed)


ALGORITHMS = {"test-linear": LinearProvider()}

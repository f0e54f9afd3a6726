"""Contextual MORE (model-based relative entropy stochastic search; Abdolmaleki et al. 2015, contextual form as in
Tangkaratt et al. 2017), the paper's CMORE baseline with ProMP weights (section 4).

Search distribution: pi(theta | c) = N(K phi(c), Sigma), phi(c) = [c, 1] (the "linear adaption" of the mean to the
context), one full covariance. One iteration (``SampleKind.EPISODES``, one episode per sample):

1. Whitening: u = L^-1 (theta - K phi(c)) with Sigma = L L^T, so the old policy is N(0, I) in u for every context.
   The KL bound is invariant under this per-context affine map; the entropy shifts by log|L|.
2. Surrogate: ridge regression of the standardised returns of the latest ``reuse_iterations`` iterations on all
   quadratic features of (u, c~) (c~ = standardised context):
       R(u, c) ~ u^T A u + u^T (a + 2 D c~) + (terms in c~ only).
3. Closed-form update maximising E[R] s.t. E_c KL(pi || pi_old) <= eps and H(pi) >= beta:
       F = (eta I - 2A)^-1,   new mean in u:  F (a + 2 D c~),   new covariance in u:  (eta + omega) F,
   with (eta, omega) minimising the dual
       g = eta eps - omega beta + 1/2 E_c[f_c^T F f_c] + 1/2 (eta + omega) log|2 pi (eta + omega) F|
           - 1/2 eta d log(2 pi),      f_c = a + 2 D c~,
   over eta > max(0, 2 lambda_max(A)), omega >= 0 (L-BFGS-B). The entropy bound is MORE's
   beta = gamma (H_old - H0) + H0.
4. Back to theta: K += L [2 F D S^-1, F a - 2 F D S^-1 c_mean] (S = context std), Sigma = L (eta + omega) F L^T.
"""

from __future__ import annotations

import copy
from typing import Any

import gymnasium as gym
import numpy as np
from scipy.optimize import minimize

from mp3rl.algorithms.base import Algorithm, SampleKind, Transitions
from mp3rl.algorithms.config import CMOREConfig
from mp3rl.algorithms.onpolicy import space_dims


def gaussian_entropy(cov: np.ndarray) -> float:
    d = cov.shape[0]
    return 0.5 * (d * np.log(2 * np.pi * np.e) + np.linalg.slogdet(cov)[1])


def quadratic_features(u: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``[n, F]``: u_i u_j (i <= j), u_i c_k, u_i, c_k c_l (k <= l), c_k, 1."""
    n, d = u.shape
    iu = np.triu_indices(d)
    ic = np.triu_indices(c.shape[1])
    uu = (u[:, :, None] * u[:, None, :])[:, iu[0], iu[1]]
    uc = (u[:, :, None] * c[:, None, :]).reshape(n, -1)
    cc = (c[:, :, None] * c[:, None, :])[:, ic[0], ic[1]]
    return np.concatenate([uu, uc, u, cc, c, np.ones((n, 1))], axis=1)


def fit_surrogate(u: np.ndarray, c: np.ndarray, y: np.ndarray, ridge: float):
    """Ridge regression of ``y`` on :func:`quadratic_features`; returns (A [d, d] symmetric, a [d], D [d, dc])."""
    d, dc = u.shape[1], c.shape[1]
    x = quadratic_features(u, c)
    coef = np.linalg.solve(x.T @ x + ridge * len(y) * np.eye(x.shape[1]), x.T @ y)
    iu = np.triu_indices(d)
    n_uu = len(iu[0])
    upper = np.zeros((d, d))
    upper[iu] = coef[:n_uu]
    quad = 0.5 * (upper + upper.T)  # u^T quad u == sum_{i<=j} coef_ij u_i u_j
    cross = coef[n_uu : n_uu + d * dc].reshape(d, dc)
    lin = coef[n_uu + d * dc : n_uu + d * dc + d]
    return quad, lin, 0.5 * cross


class CMOREPolicy:
    """Actor side: theta ~ N(K [c, 1], L L^T) (deterministic: the mean)."""

    def __init__(self, act_dim: int, ctx_dim: int, seed: int = 0) -> None:
        self.gain = np.zeros((act_dim, ctx_dim + 1))
        self.chol = np.eye(act_dim)
        self.rng = np.random.default_rng(seed)

    def seed(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def act(self, obs, *, deterministic=False, episode_start=None, sample_index=None):
        obs = np.asarray(obs, np.float64)
        mean = np.concatenate([obs, np.ones((obs.shape[0], 1))], axis=1) @ self.gain.T
        if deterministic:
            return mean, {}
        return mean + self.rng.standard_normal(mean.shape) @ self.chol.T, {}

    def load_weights(self, weights: dict[str, Any]) -> None:
        self.gain, self.chol = weights["gain"].copy(), weights["chol"].copy()


class CMORE(Algorithm):
    name = "cmore"
    sample_kind = SampleKind.EPISODES

    def __init__(self, obs_space: gym.Space, action_space: gym.Space, config: CMOREConfig, seed: int) -> None:
        self.config = config
        self.seed = seed
        self.ctx_dim, self.act_dim = space_dims(obs_space, action_space)
        self.gain = np.zeros((self.act_dim, self.ctx_dim + 1))
        self.cov = config.init_std**2 * np.eye(self.act_dim)
        self.pool: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # (contexts, thetas, returns) per iteration

    @property
    def samples_per_iteration(self) -> int:
        return self.config.num_samples

    def make_policy(self) -> CMOREPolicy:
        return CMOREPolicy(self.act_dim, self.ctx_dim, seed=self.seed)

    def policy_weights(self) -> dict[str, Any]:
        return {"gain": self.gain.copy(), "chol": np.linalg.cholesky(self.cov)}

    def mean(self, contexts: np.ndarray) -> np.ndarray:
        return np.concatenate([contexts, np.ones((len(contexts), 1))], axis=1) @ self.gain.T

    def update(self, batch: Transitions) -> dict[str, float]:
        c = self.config
        contexts = batch.obs.reshape(-1, self.ctx_dim).astype(np.float64)
        self.pool.append(
            (
                contexts,
                batch.actions.reshape(-1, self.act_dim).astype(np.float64),
                batch.rewards.reshape(-1).astype(np.float64),
            )
        )
        self.pool = self.pool[-c.reuse_iterations :]
        ctx = np.concatenate([p[0] for p in self.pool])
        theta = np.concatenate([p[1] for p in self.pool])
        returns = np.concatenate([p[2] for p in self.pool])

        chol = np.linalg.cholesky(self.cov)
        u = np.linalg.solve(chol, (theta - self.mean(ctx)).T).T
        c_mean, c_std = ctx.mean(0), ctx.std(0) + 1e-8
        ctx_std = (ctx - c_mean) / c_std
        y = (returns - returns.mean()) / (returns.std() + 1e-8)
        quad, lin, cross = fit_surrogate(u, ctx_std, y, c.ridge)

        d = self.act_dim
        log_det_l = float(np.log(np.diag(chol)).sum())
        h_old = gaussian_entropy(self.cov)
        beta_u = c.entropy_gamma * (h_old - c.min_entropy) + c.min_entropy - log_det_l
        f_all = lin[None, :] + 2 * (ctx_std[-len(contexts) :] @ cross.T)  # f_c of this iteration's contexts
        eta_min = max(0.0, 2 * float(np.linalg.eigvalsh(quad).max()))

        def dual(x: np.ndarray) -> float:
            eta, omega = x
            prec = eta * np.eye(d) - 2 * quad
            sign, log_det_prec = np.linalg.slogdet(prec)
            if sign <= 0 or eta <= 0:
                return 1e12
            f_cov = np.linalg.inv(prec)
            quad_term = np.mean(np.einsum("ni,ij,nj->n", f_all, f_cov, f_all))
            log_det = d * np.log(2 * np.pi * (eta + omega)) - log_det_prec
            return float(
                eta * c.kl_bound
                - omega * beta_u
                + 0.5 * quad_term
                + 0.5 * (eta + omega) * log_det
                - 0.5 * eta * d * np.log(2 * np.pi)
            )

        x0 = np.array([max(1.0, 2 * eta_min + 1.0), 1.0])
        res = minimize(dual, x0, method="L-BFGS-B", bounds=[(eta_min + 1e-6, 1e8), (0.0, 1e8)])
        eta, omega = res.x
        f_cov = np.linalg.inv(eta * np.eye(d) - 2 * quad)
        new_cov_u = (eta + omega) * f_cov
        gain_ctx = 2 * f_cov @ cross / c_std[None, :]  # u-mean = gain_ctx (c - c_mean) + f_cov lin
        offset = f_cov @ lin - gain_ctx @ c_mean
        old_cov = self.cov
        old_mean = self.mean(contexts)
        self.gain = self.gain + chol @ np.concatenate([gain_ctx, offset[:, None]], axis=1)
        self.cov = chol @ new_cov_u @ chol.T
        self.cov = 0.5 * (self.cov + self.cov.T)
        kl = self.kl(old_mean, old_cov, contexts)
        return {
            "trust_region/kl": kl,
            "trust_region/entropy": gaussian_entropy(self.cov),
            "trust_region/eta": float(eta),
            "trust_region/omega": float(omega),
            "train/return_mean": float(batch.rewards.mean()),
            "loss/dual_success": float(res.success),
        }

    def kl(self, old_mean: np.ndarray, old_cov: np.ndarray, contexts: np.ndarray) -> float:
        """Mean over ``contexts`` of KL(pi_new(.|c) || pi_old(.|c))."""
        d = self.act_dim
        prec_old = np.linalg.inv(old_cov)
        diff = self.mean(contexts) - old_mean
        maha = np.einsum("ni,ij,nj->n", diff, prec_old, diff)
        cov_part = np.trace(prec_old @ self.cov) - d + np.linalg.slogdet(old_cov)[1] - np.linalg.slogdet(self.cov)[1]
        return float(0.5 * (maha.mean() + cov_part))

    def state_dict(self) -> dict[str, Any]:
        return {"gain": self.gain.copy(), "cov": self.cov.copy(), "pool": copy.deepcopy(self.pool)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.gain, self.cov = state["gain"].copy(), state["cov"].copy()
        self.pool = copy.deepcopy(state["pool"])

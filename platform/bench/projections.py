"""Benchmark of the KL projection: batched torch forward and forward+backward beside its floor, one batched float64
``eigvalsh`` of the same states, and a per-state scipy solve.

    python -m mp3rl.platform.bench.projections [--batches 1,256,4096] [--dims 7,35,63] [--dtype float32]

By default every state is outside the bound (the solver runs for all of them: the worst case;
``--inside-fraction`` puts some inside). One torch thread (and one BLAS thread for numpy via threadpoolctl when
installed). Times are this thread's CPU time (on a shared machine: what the call costs on an idle core), median
per candidate over ``--rounds`` interleaved rounds (every candidate once per round, so that load from other
processes hits all alike); ratios are taken within each round and printed as median (min-max).

Floor (full covariance): ``eigvalsh`` = ``torch.linalg.eigvalsh`` of the float64 Gram matrices B^T B of the same
states (B = L_old^-1 L; the relative spectrum the dual needs). ``chain`` = the dense linear algebra any exact
projection with a Cholesky-factor output and its gradient needs besides the dual solve, timed on the same batch in
the input dtype: one Cholesky of M, one triangular inverse, three triangular solves and ten batched products
(forward: B, B^T B, chol M, U^-1, L U^-T; backward: the Cholesky-factor adjoint, M^-2, the solves with B^T and
L_old^T, the two output gradients). ``newton`` = one evaluation of the dual without eigenvalues (float64
Cholesky of M and its triangular inverse: log|M| and tr M^-1), what each iteration of a Cholesky-based Newton
would cost. The scipy baseline (brentq on the dual, explicit inverses per evaluation; ``projection_reference.py``) is timed
on at most ``--scipy-states`` states per configuration and scaled to the batch size (marked "~" when scaled).
"""

from __future__ import annotations

import argparse
import functools
import time

import numpy as np
import torch

from mp3rl.algorithms.projections.kl_cov import project_kl_cov
from mp3rl.platform.bench import figure, one_blas_thread
from mp3rl.platform.bench.projection_reference import kl_cov_projection_scipy, kl_var_projection_scipy


def _random_inputs(n: int, d: int, diag: bool, dtype: torch.dtype, seed: int = 0, inside_fraction: float = 0.0):
    """(scale, old_scale): random SPD pairs far apart (every state projected), except the first
    ``inside_fraction`` of the states, whose new covariance is the old one (inside the bound)."""
    gen = torch.Generator().manual_seed(seed)

    def spd():
        x = torch.randn(n, d, d, generator=gen, dtype=torch.float64) / d**0.5
        return x @ x.mT + 0.2 * torch.eye(d, dtype=torch.float64)

    old, new = spd(), spd()
    # scale the new covariance away from the old one so every state is projected
    new = 2.0 * new
    inside = int(round(inside_fraction * n))
    new[:inside] = old[:inside]
    if diag:
        return (
            torch.diagonal(new, dim1=-2, dim2=-1).sqrt().to(dtype),
            torch.diagonal(old, dim1=-2, dim2=-1).sqrt().to(dtype),
        )
    return torch.linalg.cholesky(new).to(dtype), torch.linalg.cholesky(old).to(dtype)


def _interleaved(candidates: dict, rounds: int, repeats: int) -> dict:
    """{name: [CPU ms per call, one median per round]}: each candidate ``repeats`` times per round, in turn (after
    one warm-up call each). This thread's CPU time: on a shared machine, what the call costs on an idle core."""
    for fn in candidates.values():
        fn()
    out: dict[str, list[float]] = {name: [] for name in candidates}
    for _ in range(rounds):
        for name, fn in candidates.items():
            samples = []
            for _ in range(repeats):
                start = time.thread_time()
                fn()
                samples.append(time.thread_time() - start)
            out[name].append(float(np.median(samples)) * 1e3)
    return out


def _newton_evaluation(gram64: torch.Tensor):
    """One f(tau) evaluation of a Newton on the dual without eigenvalues, float64 (exactness needs it): Cholesky of
    M = tau I + (1 - tau) B^T B (log|M| from its diagonal) and its triangular inverse (tr(B^T B M^-1) =
    (d - tau tr M^-1) / (1 - tau) = (d - tau ||U^-1||_F^2) / (1 - tau))."""
    eye = torch.eye(gram64.shape[-1], dtype=torch.float64)
    m = 0.5 * gram64 + 0.5 * eye

    def evaluation():
        chol = torch.linalg.cholesky(m)
        inv = torch.linalg.solve_triangular(chol, eye, upper=False)
        return torch.log(torch.diagonal(chol, dim1=-2, dim2=-1)).sum(-1), inv.square().sum((-2, -1))

    return evaluation


def _chain_floor(scale: torch.Tensor, old_scale: torch.Tensor):
    """The dense linear algebra of an exact projection besides the dual solve (module docstring), on this batch, in
    the projection's chunks of states (``kl_cov.CHUNK_BYTES``: large temporaries cost page faults, see there)."""
    from mp3rl.algorithms.projections.kl_cov import CHUNK_BYTES

    d = scale.shape[-1]
    per_chunk = max(1, CHUNK_BYTES // (d * d * scale.element_size()))
    chunks = [_chain_chunk(s, o) for s, o in zip(scale.split(per_chunk), old_scale.split(per_chunk))]
    return lambda: [chunk() for chunk in chunks]


def _chain_chunk(scale: torch.Tensor, old_scale: torch.Tensor):
    d = scale.shape[-1]
    eye = torch.eye(d, dtype=scale.dtype)
    gram = scale.mT @ scale + eye

    def chain():
        whitened = torch.linalg.solve_triangular(old_scale, scale, upper=False)
        m = whitened.mT @ whitened
        upper = torch.linalg.cholesky(gram)
        inv = torch.linalg.solve_triangular(upper, eye, upper=True)
        projected = scale @ inv.mT
        x = inv.mT @ (projected.mT @ scale) @ inv
        m_inv = inv.mT @ inv
        m_inv_sq = m_inv @ m_inv
        y = whitened @ (x + m_inv_sq + m)
        y = y - torch.linalg.solve_triangular(whitened.mT, m_inv_sq, upper=True)
        back = torch.linalg.solve_triangular(old_scale.mT, y, upper=True)
        return back @ whitened.mT, back + projected @ inv

    return chain


def _scipy_ms_per_state(scale: torch.Tensor, old_scale: torch.Tensor, diag: bool, eps: float, states: int) -> float:
    """Process-CPU ms per state of the scipy loop, numpy on one BLAS thread."""
    s = scale[:states].to(torch.float64).numpy()
    o = old_scale[:states].to(torch.float64).numpy()
    with one_blas_thread():
        if diag:
            start = time.process_time()
            for i in range(len(s)):
                kl_var_projection_scipy(s[i] ** 2, o[i] ** 2, eps)
        else:
            covs, old_covs = s @ np.swapaxes(s, -1, -2), o @ np.swapaxes(o, -1, -2)
            start = time.process_time()
            for i in range(len(s)):
                kl_cov_projection_scipy(covs[i], old_covs[i], eps)
        return (time.process_time() - start) * 1e3 / len(s)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="mp3rl bench projections", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--batches", default="1,256,4096", help="comma-separated batch sizes (states)")
    parser.add_argument("--dims", default="7,35,63", help="comma-separated Gaussian dimensions")
    parser.add_argument("--dtype", default="float32", choices=("float32", "float64"))
    parser.add_argument("--eps", type=float, default=0.001, help="covariance bound (nats, 1/2 convention)")
    parser.add_argument(
        "--repeats", type=int, default=3, help="calls per candidate and round (times up to 20 for small batches)"
    )
    parser.add_argument("--rounds", type=int, default=5, help="interleaved timing rounds")
    parser.add_argument(
        "--scipy-states",
        type=int,
        default=128,
        help="states the scipy loop is timed on per configuration (0: skip scipy)",
    )
    parser.add_argument("--kinds", default="full,diag", help="full and/or diag")
    parser.add_argument(
        "--inside-fraction",
        type=float,
        default=0.0,
        help="fraction of states already inside the bound (they skip the eigendecomposition)",
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    dtype = getattr(torch, args.dtype)
    batches = [int(b) for b in args.batches.split(",")]
    dims = [int(d) for d in args.dims.split(",")]
    kinds = args.kinds.split(",")
    for kind in kinds:
        if kind not in ("full", "diag"):
            raise ValueError(f"--kinds entries must be 'full' or 'diag', got {kind!r}")
    rounds = max(1, args.rounds)

    print(
        f"KL covariance projection, {args.dtype}, eps_cov={args.eps}, 1 thread, "
        f"{args.inside_fraction:.0%} of the states inside the bound"
    )
    print(
        f"CPU ms per call (this thread), median of {rounds} interleaved rounds; eig = batched float64 eigvalsh of "
        f"the same states, chain = the linear algebra besides the dual solve (module docstring); '/eig' = ratio "
        f"to eig in the same round, median (min-max); scipy loop = per-state brentq on the dual (CPU ms; '~' = "
        f"timed on {args.scipy_states} states and scaled), ratio = scipy / ours"
    )
    header = (
        f"{'cov':5s} {'batch':>6s} {'dim':>4s} | {'forward':>8s} {'fwd+bwd':>8s} | {'eig':>8s} "
        f"{'fwd/eig':>16s} {'fwd+bwd/eig':>16s} {'chain/eig':>10s} {'newton/eig':>11s} | "
        f"{'scipy loop':>11s} {'/fwd':>7s} {'/fwd+bwd':>8s}"
    )
    print(header)
    print("-" * len(header))
    results: dict[tuple, object] = {}
    for kind in kinds:
        diag = kind == "diag"
        for d in dims:
            for n in batches:
                scale, old_scale = _random_inputs(n, d, diag, dtype, inside_fraction=args.inside_fraction)
                leaf = scale.clone().requires_grad_(True)

                def forward(scale=scale, old_scale=old_scale, diag=diag):
                    with torch.no_grad():
                        project_kl_cov(scale, old_scale, args.eps, diag)

                def forward_backward(leaf=leaf, old_scale=old_scale, diag=diag):
                    leaf.grad = None
                    project_kl_cov(leaf, old_scale, args.eps, diag).sum().backward()

                candidates = {"fwd": forward, "fwd+bwd": forward_backward}
                if not diag:
                    whitened = torch.linalg.solve_triangular(
                        old_scale.to(torch.float64), scale.to(torch.float64), upper=False
                    )
                    gram64 = whitened.mT @ whitened
                    candidates["eig"] = functools.partial(torch.linalg.eigvalsh, gram64)
                    candidates["chain"] = _chain_floor(scale, old_scale)
                    candidates["newton"] = _newton_evaluation(gram64)
                # small batches are cheap and noisier: more repeats per round
                repeats = args.repeats * max(1, min(20, 256 // n))
                timing = _interleaved(candidates, rounds, repeats)
                med = {name: float(np.median(v)) for name, v in timing.items()}
                line = f"{kind:5s} {n:6d} {d:4d} | {med['fwd']:8.2f} {med['fwd+bwd']:8.2f} |"
                if not diag:
                    ratio = {name: np.asarray(timing[name]) / np.asarray(timing["eig"]) for name in timing}
                    fmt = lambda r: f"{np.median(r):5.2f}x ({r.min():.2f}-{r.max():.2f})"  # noqa: E731
                    line += (
                        f" {med['eig']:8.2f} {fmt(ratio['fwd']):>16s} {fmt(ratio['fwd+bwd']):>16s} "
                        f"{np.median(ratio['chain']):9.2f}x {np.median(ratio['newton']):10.2f}x |"
                    )
                    results[(kind, n, d, "ratio")] = ratio["fwd+bwd"]
                    results[(kind, n, d, "chain")] = ratio["chain"]
                    results[(kind, n, d, "newton")] = ratio["newton"]
                else:
                    line += f" {'':8s} {'':16s} {'':16s} {'':10s} {'':11s} |"
                if args.scipy_states > 0:
                    states = min(n, args.scipy_states)
                    per_state = _scipy_ms_per_state(scale, old_scale, diag, args.eps, states)
                    total = per_state * n
                    mark = "~" if states < n else " "
                    line += f" {mark}{total:10.1f} {total / med['fwd']:6.1f}x {total / med['fwd+bwd']:7.1f}x"
                    results[(kind, n, d, "scipy")] = total
                results[(kind, n, d, "fwd")] = med["fwd"]
                results[(kind, n, d, "fwd+bwd")] = med["fwd+bwd"]
                print(line, flush=True)
                for name, key in (("fwd", "fwd"), ("fwd_bwd", "fwd+bwd"), ("eig", "eig")):
                    if key in med:
                        figure(f"projections.{kind}.b{n}.d{d}.{name}_ms", med[key], "ms")
    _print_targets(results)


def _print_targets(results: dict) -> None:
    """The issues' targets (full covariance, one core), checked against the CPU times measured above."""
    lines = []
    for n in (256, 4096):
        if ("full", n, 35, "ratio") in results:
            r, chain = results[("full", n, 35, "ratio")], results[("full", n, 35, "chain")]
            newton = float(np.median(results[("full", n, 35, "newton")]))
            value = float(np.median(r))
            lines.append(
                f"full {n} x 35 forward+backward {value:.2f}x one float64 eigvalsh ({r.min():.2f}-"
                f"{r.max():.2f}; target <= 1.0x): {'met' if value <= 1.0 else 'NOT met'}; the "
                f"chain besides the dual solve alone costs {float(np.median(chain)):.2f}x eigvalsh, one "
                f"eigenvalue-free Newton evaluation (float64 Cholesky + inverse) {newton:.2f}x"
            )
    if ("full", 4096, 35, "scipy") in results:
        fwd = results[("full", 4096, 35, "scipy")] / results[("full", 4096, 35, "fwd")]
        bwd = results[("full", 4096, 35, "scipy")] / results[("full", 4096, 35, "fwd+bwd")]
        lines.append(
            f"full 4096 x 35 vs scipy loop: forward {fwd:.1f}x, forward+backward {bwd:.1f}x "
            f"(target >= 20x): forward {'met' if fwd >= 20 else 'NOT met'}"
        )
    singles = {d: v for (kind, n, d, what), v in results.items() if kind == "full" and n == 1 and what == "fwd+bwd"}
    if singles:
        worst = max(singles.values())
        lines.append(
            "single covariance forward+backward "
            + ", ".join(f"d={d}: {v:.2f} ms" for d, v in singles.items())
            + f" (target <= 1 ms): {'met' if worst <= 1.0 else 'NOT met for the largest'}"
        )
    if lines:
        print("\ntargets (CPU time, one thread):")
        for line in lines:
            print("  " + line)


if __name__ == "__main__":
    main()

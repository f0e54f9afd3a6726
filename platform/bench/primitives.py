"""Benchmark: ProDMP trajectory generation, mp3rl (numpy and torch) beside MP_PyTorch 0.1.4 on the same config.

Config (the performance goal's): 7 DoF, 5 basis functions, 100 steps of 0.01 s, tau = 1 s, alpha = 25, alpha_phase = 3,
replanning from t_b = 0.5 s (``--t-b``) with a random position and a non-zero random velocity there, batch 1, 64
and 1024. Inputs in MP_PyTorch's convention (times [B, T], t_b [B], also handed to mp3rl), and mp3rl's own shared
grid (times [T], one t_b) for comparison. Timed: one call producing positions and velocities from parameters (the
basis is pre-computed once, outside the timing, by both). Also timed: the env-side batch-1 call ``ProDMP.plan`` on
a bound time grid (what the segment wrapper runs per segment).

Timing: CPU time of this process (one thread: ``torch.set_num_threads(1)``, BLAS limited to 1 thread), in
``--rounds`` interleaved rounds (every candidate once per round, median per candidate and round), so that load from
other processes hits all candidates alike. Printed: the median over rounds, each speed-up as MP_PyTorch's time over
ours in the same round (median and min-max range over rounds), and the max abs difference of the outputs against
MP_PyTorch relative to the trajectory range (ours with MP_PyTorch's basis scheme on its grid: the exactness figure;
and ours with the default basis: MP_PyTorch's trapezoid error).

Run: ``mp3rl bench primitives`` (or ``python -m mp3rl.platform.bench.primitives``).
"""

from __future__ import annotations

import argparse
import functools
import time

import numpy as np
import torch

from mp3rl.envs.primitives.prodmp import ProDMP
from mp3rl.platform.bench import figure, one_blas_thread

NUM_DOF, NUM_BASIS, NUM_STEPS, DT, TAU, T_B = 7, 5, 100, 0.01, 1.0, 0.5
TARGETS = {1: 30.0, 1024: 8.0}  # the performance goal: speed-up over MP_PyTorch at these batch sizes


def _median_time(fn, min_seconds: float, min_calls: int = 5) -> float:
    """Median CPU seconds per call of ``fn`` over enough calls to fill ``min_seconds`` (after one warm-up call).

    This process's CPU time (one thread): equal to wall time on an idle core, and not inflated by other processes
    on a shared machine.
    """
    fn()
    samples: list[float] = []
    start = time.process_time()
    while len(samples) < min_calls or time.process_time() - start < min_seconds:
        t0 = time.process_time()
        fn()
        samples.append(time.process_time() - t0)
    return float(np.median(samples))


def _interleaved(candidates: dict, rounds: int, min_seconds: float) -> dict:
    """{name: [median CPU seconds per call, one per round]}: every candidate timed once per round, in turn."""
    out: dict[str, list[float]] = {name: [] for name in candidates}
    for _ in range(rounds):
        for name, fn in candidates.items():
            out[name].append(_median_time(fn, min_seconds / rounds, 3))
    return out


def _mp_pytorch_prodmp(dtype):
    from mp_pytorch.mp import MPFactory

    return MPFactory.init_mp(
        mp_type="prodmp",
        num_dof=NUM_DOF,
        tau=TAU,
        dtype=dtype,
        mp_args=dict(
            num_basis=NUM_BASIS,
            basis_bandwidth_factor=3,
            num_basis_outside=0,
            alpha=25,
            alpha_phase=3,
            dt=DT,
            weights_scale=1,
            goal_scale=1,
            auto_scale_basis=False,
            relative_goal=False,
            disable_goal=False,
        ),
    )


def _call_reference(reference, args):
    """MP_PyTorch positions and velocities for ``args = (params, times, t_b, pos0, vel0)`` tensors."""
    params, times, init_time, init_pos, init_vel = args
    reference.update_inputs(times=times, params=params, init_time=init_time, init_pos=init_pos, init_vel=init_vel)
    return reference.get_traj_pos(), reference.get_traj_vel()


def run(
    batches=(1, 64, 1024), min_seconds: float = 0.5, dtype=np.float64, rounds: int = 5, t_b: float = T_B
) -> list[dict]:
    """Measure every batch size; returns one dict of figures per batch.

    Keys: ``batch``; ``<name>_s`` (median over rounds of CPU seconds per call) and ``<name>_rounds`` (per round)
    for ``numpy`` / ``torch`` (MP_PyTorch's input convention), ``numpy_shared`` (times [T]), ``mp_pytorch``,
    ``plan`` (batch 1); ``speedup_<name>`` = (median, min, max) over rounds of mp_pytorch / name; ``range`` of the
    reference positions, ``diff_same_grid`` / ``rel_same_grid`` (max abs / relative to the range, positions and
    velocities, numpy and torch) and ``diff_default_pos`` / ``diff_default_vel``.
    """
    torch.set_num_threads(1)
    tdtype = torch.float64 if dtype == np.float64 else torch.float32
    ours = ProDMP(NUM_DOF, NUM_BASIS, tau=TAU, alpha=25.0, alpha_phase=3.0, dtype=dtype)
    same_grid = ProDMP(
        NUM_DOF, NUM_BASIS, tau=TAU, alpha=25.0, alpha_phase=3.0, basis_dt=DT, basis_quadrature="trapezoid", dtype=dtype
    )
    ours.bind_time_grid(DT, int(round(t_b / DT)) + NUM_STEPS)
    start_step = int(round(t_b / DT))
    times = (t_b + np.arange(1, NUM_STEPS + 1) * DT).astype(dtype)
    try:
        reference = _mp_pytorch_prodmp(tdtype)
    except ImportError:
        reference = None
    rows = []
    rng = np.random.default_rng(0)
    for batch in batches:
        params = (rng.normal(size=(batch, ours.num_params)) * 100).astype(dtype)
        pos0 = rng.normal(size=(batch, NUM_DOF)).astype(dtype)
        vel0 = rng.normal(size=(batch, NUM_DOF)).astype(dtype)
        times_b = np.broadcast_to(times, (batch, NUM_STEPS)).copy()
        init_b = np.full(batch, t_b, dtype=dtype)
        np_args = (params, times_b, init_b, pos0, vel0)
        t_args = tuple(torch.as_tensor(x) for x in np_args)
        row: dict = {"batch": batch}
        candidates = {
            "numpy": functools.partial(ours.trajectory, *np_args),
            "torch": functools.partial(ours.trajectory, *t_args),
            "numpy_shared": functools.partial(ours.trajectory, params, times, t_b, pos0, vel0),
        }
        if batch == 1:
            plan_args = (
                params[0].astype(np.float64),
                start_step,
                NUM_STEPS,
                pos0[0].astype(np.float64),
                vel0[0].astype(np.float64),
            )
            candidates["plan"] = functools.partial(ours.plan, *plan_args)
        if reference is not None:
            call_reference = functools.partial(_call_reference, reference, t_args)
            candidates["mp_pytorch"] = call_reference
        with one_blas_thread():
            timings = _interleaved(candidates, rounds, min_seconds)
        for name, per_round in timings.items():
            row[f"{name}_s"] = float(np.median(per_round))
            row[f"{name}_rounds"] = per_round
        if reference is not None:
            for name in ("numpy", "torch", "numpy_shared"):
                ratios = np.asarray(timings["mp_pytorch"]) / np.asarray(timings[name])
                row[f"speedup_{name}"] = (float(np.median(ratios)), float(ratios.min()), float(ratios.max()))
            ref_pos, ref_vel = (x.detach().numpy() for x in call_reference())
            row["range"] = float(np.ptp(ref_pos))
            diffs = []
            for out in (
                same_grid.trajectory(*np_args),
                [x.numpy() for x in same_grid.trajectory(*t_args)],
                same_grid.trajectory(params, times, t_b, pos0, vel0),
            ):
                diffs += [
                    np.abs(out[0] - ref_pos).max() / np.ptp(ref_pos),
                    np.abs(out[1] - ref_vel).max() / np.ptp(ref_vel),
                ]
            row["rel_same_grid"] = float(max(diffs))
            sg_pos, sg_vel = same_grid.trajectory(*np_args)
            row["diff_same_grid"] = float(max(np.abs(sg_pos - ref_pos).max(), np.abs(sg_vel - ref_vel).max()))
            pos, vel = ours.trajectory(*np_args)
            row["diff_default_pos"] = float(np.abs(pos - ref_pos).max())
            row["diff_default_vel"] = float(np.abs(vel - ref_vel).max())
        rows.append(row)
    return rows


def wrapper_overhead(ks=(1, 5, 25, 100), episodes: int = 100, episode_steps: int = 100, rounds: int = 3) -> dict:
    """CPU microseconds per env step that the segment wrapper adds (ProDMP, PD, 7 DoF) around an env whose step
    costs nothing, for each planning horizon k (best of ``rounds``)."""
    import gymnasium as gym

    from mp3rl.envs.mp_config import ControllerConfig, MPConfig, SegmentConfig
    from mp3rl.envs.segment_wrapper import SegmentWrapper

    class NullTask(gym.Env):
        """An MP task whose step returns a constant: isolates the wrapper's own cost."""

        def __init__(self):
            self.dt, self.mp_num_dof = 0.01, NUM_DOF
            self.context_mask = np.zeros(10, dtype=bool)
            self.context_mask[:2] = True
            self.observation_space = gym.spaces.Box(-np.inf, np.inf, (10,), dtype=np.float64)
            self.action_space = gym.spaces.Box(-1.0, 1.0, (NUM_DOF,), dtype=np.float64)
            self._q, self._v = np.zeros(NUM_DOF), np.zeros(NUM_DOF)
            self._result = (np.zeros(10), 0.0, False, False, {})

        def mp_state(self):
            return self._q, self._v

        def reset(self, *, seed=None, options=None):
            return self._result[0], {}

        def step(self, action):
            return self._result

    out = {}
    for k in ks:
        env = SegmentWrapper(
            NullTask(),
            MPConfig(num_basis=NUM_BASIS),
            ControllerConfig(p_gains=1.0, d_gains=0.1),
            SegmentConfig(replan_every=k),
            episode_steps=episode_steps,
        )
        action_shape = env.action_space.shape
        assert action_shape is not None  # a Box space always has a shape
        params = np.zeros(action_shape)
        best = np.inf
        for _ in range(rounds):
            steps, t0 = 0, time.process_time()
            for _ in range(episodes):
                env.reset()
                done = False
                while not done:
                    _, _, term, trunc, info = env.step(params)
                    steps += info["segment_length"]
                    done = term or trunc
            best = min(best, (time.process_time() - t0) / steps)
        out[k] = best * 1e6
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="mp3rl bench primitives", description=__doc__.split("\n")[0])
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 64, 1024])
    parser.add_argument("--seconds", type=float, default=1.0, help="minimum timing time per candidate (all rounds)")
    parser.add_argument("--rounds", type=int, default=5, help="interleaved timing rounds")
    parser.add_argument("--t-b", type=float, default=T_B, help="replanning time t_b in s")
    parser.add_argument("--float32", action="store_true", help="float32 instead of float64")
    parser.add_argument("--no-wrapper", action="store_true", help="skip the segment-wrapper overhead table")
    args = parser.parse_args(argv)
    dtype = np.float32 if args.float32 else np.float64
    rows = run(tuple(args.batches), args.seconds, dtype, max(1, args.rounds), args.t_b)
    print(
        f"ProDMP generation: {NUM_DOF} DoF, {NUM_BASIS} basis, {NUM_STEPS} steps, replanning from t_b = "
        f"{args.t_b} s (non-zero velocity), {np.dtype(dtype).name}, 1 thread; CPU ms per call, median of "
        f"{args.rounds} interleaved rounds; inputs as MP_PyTorch takes them (times [B, T], t_b [B])"
    )
    print(
        f"{'batch':>6} {'mp_pytorch':>11} {'numpy':>9} {'x (range)':>18} {'torch':>9} {'x (range)':>18} "
        f"{'numpy [T]':>10} {'plan (env)':>11} {'rel |diff|':>11} {'|diff| dflt':>12}"
    )
    for r in rows:
        plan = f"{r['plan_s'] * 1e3:11.4f}" if "plan_s" in r else f"{'':>11}"
        if "mp_pytorch_s" not in r:
            print(
                f"{r['batch']:>6} {'n/a':>11} {r['numpy_s'] * 1e3:9.4f} {'':>18} {r['torch_s'] * 1e3:9.4f} "
                f"{'':>18} {r['numpy_shared_s'] * 1e3:10.4f} {plan} (mp_pytorch not installed)"
            )
            continue
        ratio = {name: "{:6.1f}x ({:4.1f}-{:4.1f})".format(*r[f"speedup_{name}"]) for name in ("numpy", "torch")}
        print(
            f"{r['batch']:>6} {r['mp_pytorch_s'] * 1e3:11.4f} {r['numpy_s'] * 1e3:9.4f} {ratio['numpy']:>18} "
            f"{r['torch_s'] * 1e3:9.4f} {ratio['torch']:>18} {r['numpy_shared_s'] * 1e3:10.4f} {plan} "
            f"{r['rel_same_grid']:11.2e} {max(r['diff_default_pos'], r['diff_default_vel']):12.2e}"
        )
    print(
        "x = mp_pytorch CPU time / ours in the same round (median, min-max over rounds). rel |diff|: max abs "
        "difference to MP_PyTorch / the trajectory range, positions and velocities, numpy, torch and shared-grid "
        "calls of mp3rl with basis_dt=0.01, basis_quadrature='trapezoid' (MP_PyTorch's scheme); |diff| dflt: "
        "mp3rl's exact default basis (the difference is MP_PyTorch's trapezoid error)."
    )
    checks = []
    for r in rows:
        target = TARGETS.get(r["batch"])
        if target is not None and "speedup_numpy" in r:
            for name in ("numpy", "torch"):
                got = r[f"speedup_{name}"][0]
                checks.append(
                    f"batch {r['batch']} {name} {got:.1f}x (target >= {target:.0f}x): "
                    f"{'met' if got >= target else 'NOT met'}"
                )
    if checks:
        print("targets (speed-up over MP_PyTorch): " + "; ".join(checks))
    for r in rows:
        for name in ("numpy", "torch", "numpy_shared", "plan", "mp_pytorch"):
            if f"{name}_s" in r:
                figure(f"primitives.b{r['batch']}.{name}_ms", r[f"{name}_s"] * 1e3, "ms")
    if not args.no_wrapper:
        overhead = wrapper_overhead()
        print(
            "segment wrapper overhead (ProDMP + PD, 7 DoF, T = 100, env step of zero cost), CPU us per env step: "
            + ", ".join(f"k={k}: {us:.2f}" for k, us in overhead.items())
        )
        for k, us in overhead.items():
            figure(f"primitives.k{k}.wrapper_us_per_step", us, "us")


if __name__ == "__main__":
    main()

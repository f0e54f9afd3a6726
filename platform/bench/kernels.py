"""``mp3rl bench kernels``: which numeric kernels make the same seed give other numbers on other CPUs.

The same short training (PPO and MP3-BB on the dense reacher, one process: actors' numpy policy, the learner's
torch update) runs in fresh subprocesses under each setting of the variables that choose CPU kernels, as a CPU of
another generation would choose them by itself:

* ``OPENBLAS_CORETYPE``: the kernel numpy's OpenBLAS uses (the rollout policy's matrix products). OpenBLAS picks it
  from the CPU at start-up; the variable forces one (Haswell = AVX2, SkylakeX = AVX-512, Zen, Sandybridge = AVX).
* ``ATEN_CPU_CAPABILITY``: the vector width of torch's own kernels (the learner's elementwise ops, reductions).
* ``MKL_CBWR``: MKL's conditional numerical reproducibility (torch's matrix products on x86-64 go through MKL).

Per setting it prints a digest of every logged number and of the final weights, which settings agree with the
first (this machine's own choice), and the run time, so the cost of forcing a common kernel is measured beside
its effect. A setting this CPU cannot run (a kernel needing instructions it lacks) is reported as failed.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import time

SETTINGS = [
    {},
    {"OPENBLAS_CORETYPE": "Haswell"},
    {"OPENBLAS_CORETYPE": "SkylakeX"},
    {"OPENBLAS_CORETYPE": "Zen"},
    {"OPENBLAS_CORETYPE": "Sandybridge"},
    {"ATEN_CPU_CAPABILITY": "avx2"},
    {"ATEN_CPU_CAPABILITY": "default"},
    {"MKL_CBWR": "AVX2"},
    {"MKL_CBWR": "COMPATIBLE"},
    {"OPENBLAS_CORETYPE": "Haswell", "ATEN_CPU_CAPABILITY": "avx2", "MKL_CBWR": "AVX2"},
]
KERNEL_VARIABLES = ("OPENBLAS_CORETYPE", "ATEN_CPU_CAPABILITY", "MKL_CBWR")

_CHILD = r"""
import hashlib, json, sys, time
import numpy as np, torch
torch.set_num_threads(1)
from threadpoolctl import threadpool_info, threadpool_limits
threadpool_limits(1)
from mp3rl.algorithms.loop import train
from mp3rl.platform import algorithm_catalog
out = {}
for algorithm, overrides, steps in json.loads(sys.argv[1]):
    resolved = algorithm_catalog.resolve(algorithm, "mp3rl/Reacher5d-v0", overrides)
    algo = resolved.build(0)
    t0 = time.perf_counter()
    log = train(algo, "mp3rl/Reacher5d-v0", env_steps=steps, num_envs=4, seed=0, eval_every=1, eval_episodes=2,
                env_kwargs=resolved.env_kwargs)
    seconds = time.perf_counter() - t0
    metrics = [{k: v for k, v in m.items() if not k.startswith(("time/", "system/"))} for m in log.metrics]
    numbers = json.dumps([log.eval_return, metrics], sort_keys=True, default=float)
    state = torch.nn.utils.parameters_to_vector(algo.policy.parameters()).detach().numpy()
    out[algorithm] = {"history": hashlib.sha256(numbers.encode()).hexdigest()[:16],
                      "weights": hashlib.sha256(state.tobytes()).hexdigest()[:16], "seconds": seconds,
                      "final": float(log.eval_return[-1])}
blas = [f"{i.get('internal_api')} kernel={i.get('architecture')}" for i in threadpool_info() if i.get("user_api") == "blas"]
out["_kernels"] = {"blas": blas, "torch": torch.backends.cpu.get_cpu_capability()}
print("RESULT " + json.dumps(out))
"""

RUNS = [
    ("ppo", {"num_samples": 2000, "num_minibatches": 4, "epochs": 4}, 6000),
    ("mp3-bb", {"num_samples": 16, "epochs": 20, "epochs_critic": 20}, 16 * 200 * 3),
]


def run_setting(setting: dict[str, str]) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in KERNEL_VARIABLES}
    env.update(setting)
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD, json.dumps(RUNS)], env=env, capture_output=True, text=True, timeout=1800
    )
    line = next((x for x in proc.stdout.splitlines() if x.startswith("RESULT ")), None)
    if proc.returncode != 0 or line is None:
        return {"error": ((proc.stderr or proc.stdout).strip().splitlines() or ["no output"])[-1][:200]}
    return json.loads(line[len("RESULT ") :])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="mp3rl bench kernels", description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", type=int, nargs="*", default=None, help="indices of SETTINGS to run")
    args = parser.parse_args(argv)
    chosen = [SETTINGS[i] for i in args.only] if args.only else SETTINGS
    print("this machine: " + ", ".join(f"{k}={os.environ.get(k, 'unset')}" for k in KERNEL_VARIABLES), flush=True)
    results = []
    for setting in chosen:
        t0 = time.perf_counter()
        result = run_setting(setting)
        results.append((setting, result))
        name = ", ".join(f"{k}={v}" for k, v in setting.items()) or "(as this machine chooses)"
        print(f"{name}: done in {time.perf_counter() - t0:.0f} s", flush=True)
    base = results[0][1]
    print(f"\n{'setting':<72} {'kernels':<34} " + " ".join(f"{a:>30}" for a, _, _ in RUNS))
    for setting, result in results:
        name = ", ".join(f"{k}={v}" for k, v in setting.items()) or "(as this machine chooses)"
        if "error" in result:
            print(f"{name:<72} failed: {result['error']}")
            continue
        kernels = f"{'/'.join(result['_kernels']['blas'])} torch={result['_kernels']['torch']}"
        cells = []
        for algorithm, _, _ in RUNS:
            r, b = result[algorithm], base.get(algorithm, {})
            same = "same" if r["history"] == b.get("history") and r["weights"] == b.get("weights") else "DIFFERS"
            ratio = r["seconds"] / b["seconds"] if b.get("seconds") else float("nan")
            cells.append(f"{same:>7} {r['final']:>10.3f} x{ratio:>5.2f}")
        print(f"{name:<72} {kernels:<34} " + " ".join(f"{c:>30}" for c in cells))
    digest = hashlib.sha256(json.dumps([r for _, r in results], sort_keys=True, default=str).encode()).hexdigest()
    print(
        f"\n(same / DIFFERS: every logged number and the final policy weights against the first row; the time "
        f"ratio is the training's wall time over the first row's; digest {digest[:12]})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

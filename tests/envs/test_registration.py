"""gymnasium registration on import: every step-based id and its MP variants, in a fresh interpreter
that imports nothing but ``gymnasium`` and ``mp3rl.envs``.

The reference for what an MP variant id must build is :func:`mp3rl.envs.make` with the MP arguments spelled out
(the path the platform uses); the fresh interpreter goes through ``gymnasium.make`` / ``gymnasium.make_vec`` only.
"""

from __future__ import annotations

import importlib
import json
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import mp3rl.envs as E
from mp3rl.envs import registry as R

# A fresh interpreter: registration happens on import, nothing heavy is imported, and the ids work with gymnasium.
FRESH = r"""
import json, sys
import numpy as np
import gymnasium, mp3rl.envs
ids = sorted(k for k in gymnasium.registry if k.startswith("mp3rl/"))
heavy = sorted(m for m in sys.modules if m.split(".")[0] in ("mujoco", "metaworld", "torch", "ray", "mlflow")
               or m.startswith("mp3rl.envs.tasks") or m in ("mp3rl.envs.segment_wrapper", "mp3rl.envs.metaworld_tasks"))
out = {"ids": ids, "heavy_after_import": heavy, "runs": []}
for env_id, kwargs, seed in json.loads(sys.argv[1]):
    env = gymnasium.make(env_id, **kwargs)
    obs, _ = env.reset(seed=seed)
    space = env.action_space
    action = np.clip(np.linspace(-0.3, 0.3, space.shape[0]), space.low, space.high)
    obs2, reward, terminated, truncated, info = env.step(action)
    try:
        cfg = env.get_wrapper_attr("resolved_config")  # the segment wrapper's, under gymnasium's wrappers
    except AttributeError:
        cfg = None  # a step-based env
    out["runs"].append({"id": env_id, "action_shape": list(space.shape), "obs0": obs.tolist(), "obs1": obs2.tolist(),
                        "reward": float(reward), "segment_length": info.get("segment_length"),
                        "spec_max_episode_steps": env.spec.max_episode_steps,
                        "config": json.loads(json.dumps(cfg, default=str))})
    env.close()
for mode in ("sync", "async"):
    vec = gymnasium.make_vec("mp3rl/PointReach-ProDMPReplan-v0", num_envs=2, vectorization_mode=mode)
    obs, _ = vec.reset(seed=[3, 4])
    actions = np.tile(np.linspace(-0.5, 0.5, vec.single_action_space.shape[0]), (2, 1))
    obs2, rewards, _, _, _ = vec.step(actions)
    out["vec_" + mode] = {"obs0": obs.tolist(), "rewards": rewards.tolist()}
    vec.close()
print("RESULT" + json.dumps(out))
"""

# (id, gymnasium.make kwargs, seed) and the reference mp3rl.envs.make call (task, mp, replan_every, overrides)
CASES = [
    (("mp3rl/Reacher5d-v0", {}, 0), ("mp3rl/Reacher5d-v0", None, None, {})),
    (("mp3rl/Reacher5dSparse-ProMP-v0", {}, 1), ("mp3rl/Reacher5dSparse-v0", "promp", None, {})),
    (("mp3rl/BoxPushingDense-ProDMPReplan-v0", {}, 2), ("mp3rl/BoxPushingDense-v0", "prodmp", 25, {})),
    (("mp3rl/PointReachSparse-DMP-v0", {}, 3), ("mp3rl/PointReachSparse-v0", "dmp", None, {})),
    (("mp3rl/PointReach-ProDMPReplan-v0", {"replan_every": 7}, 4), ("mp3rl/PointReach-v0", "prodmp", 7, {})),
    (
        ("mp3rl/PointReach-ProDMP-v0", {"mp_config": {"num_basis": 4}, "segment": {"gamma": 0.9}}, 5),
        ("mp3rl/PointReach-v0", "prodmp", None, {"mp_config": {"num_basis": 4}, "segment": {"gamma": 0.9}}),
    ),
    (("mp3rl/MetaWorld-reach-ProDMPReplan-v3", {}, 6), ("mp3rl/MetaWorld-reach-v3", "prodmp", 100, {})),
]


def _reference(task, mp, k, overrides, seed):
    env = E.make(task, mp=mp, replan_every=k, **overrides)
    obs, _ = env.reset(seed=seed)
    space = env.action_space
    action = np.clip(np.linspace(-0.3, 0.3, space.shape[0]), space.low, space.high)
    obs2, reward, _, _, info = env.step(action)
    cfg = json.loads(json.dumps(getattr(env, "resolved_config", None), default=str))
    env.close()
    return {
        "action_shape": list(space.shape),
        "obs0": obs.tolist(),
        "obs1": obs2.tolist(),
        "reward": float(reward),
        "segment_length": info.get("segment_length"),
        "config": cfg,
    }


@pytest.fixture(scope="module")
def fresh():
    proc = subprocess.run(
        [sys.executable, "-c", FRESH, json.dumps([c[0] for c in CASES])], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT")][-1]
    return json.loads(line[len("RESULT") :])


def _expected_ids() -> set[str]:
    """Every id the scheme promises, derived here from the loaded task specs (not from the catalog)."""
    out = set()
    for task in E.list_tasks():
        spec = E.task_spec(task)
        if not spec.mp_defaults:
            continue
        out.add(task)
        base, version = task.rsplit("-v", 1)
        out |= {f"{base}-{s}-v{version}" for s in ("ProDMP", "ProMP", "DMP")}
        if spec.mp_defaults.get("replan", {}).get("segment", {}).get("replan_every") is not None:
            out.add(f"{base}-ProDMPReplan-v{version}")
    return out


def test_import_registers_every_id_and_imports_no_task_module(fresh):
    assert fresh["heavy_after_import"] == []
    ids = set(fresh["ids"])
    assert _expected_ids() <= ids
    assert {
        "mp3rl/BoxPushingDense-ProDMPReplan-v0",
        "mp3rl/BoxPushingDense-ProMP-v0",
        "mp3rl/MetaWorld-reach-ProDMPReplan-v3",
        "mp3rl/MetaWorld-pick-place-ProMP-v3",
        "mp3rl/TableTennisWind-ProDMPReplan-v0",
        "mp3rl/BeerPong-ProMP-v0",
    } <= ids
    assert "mp3rl/BeerPong-ProDMPReplan-v0" not in ids  # the paper does not replan Beer Pong: no default k
    # 65 tasks (15 own + 50 Meta-World): 65 step-based, 3 x 65 black-box, 64 replanning ids
    # (counted in the fresh interpreter: tests of other folders may register plugin tasks in this one)
    assert len(ids) == 65 + 3 * 65 + 64 and ids <= set(R.env_ids())


@pytest.mark.parametrize("index", range(len(CASES)), ids=[c[0][0] for c in CASES])
def test_gymnasium_make_builds_the_papers_setting(fresh, index):
    (env_id, kwargs, seed), (task, mp, k, overrides) = CASES[index]
    got = fresh["runs"][index]
    assert got["id"] == env_id
    ref = _reference(task, mp, k, overrides, seed)
    assert got["action_shape"] == ref["action_shape"]
    assert got["obs0"] == ref["obs0"] and got["obs1"] == ref["obs1"] and got["reward"] == ref["reward"]
    assert got["segment_length"] == ref["segment_length"]
    if mp is not None:
        assert got["config"] == ref["config"] and got["config"]["mp"]["mp_type"] == mp
        assert got["spec_max_episode_steps"] is None  # one MP step is a segment; the wrapper ends the episode at T
        assert got["segment_length"] == (k or E.task_spec(task).max_episode_steps)


def test_registered_settings_are_the_tasks_defaults():
    assert E.make("mp3rl/BoxPushingDense-ProDMPReplan-v0").resolved_config["segment"] == {
        **E.make("mp3rl/BoxPushingDense-v0", mp="prodmp", replan_every=25).resolved_config["segment"]
    }
    seg = E.make("mp3rl/BoxPushingDense-ProDMPReplan-v0").resolved_config["segment"]
    assert (seg["replan_every"], seg["max_plans"]) == (25, None)  # table 2's k; T / k = 4 plans (code: at most 4)
    mp = E.make("mp3rl/MetaWorld-reach-ProMP-v3").resolved_config["mp"]
    assert (mp["mp_type"], mp["num_basis"], mp["num_basis_zero_start"], mp["weights_scale"]) == ("promp", 5, 1, 10.0)
    assert gym.spec("mp3rl/TableTennis-ProDMPReplan-v0").kwargs == {
        "task": "mp3rl/TableTennis-v0",
        "mp": "prodmp",
        "replan_every": 50,
    }
    with pytest.raises(ValueError, match="MP variant"):
        E.make("mp3rl/Reacher5d-ProDMP-v0", mp="promp")
    with pytest.raises(KeyError, match="MP variant of 'mp3rl/Reacher5d-v0'"):
        E.task_spec("mp3rl/Reacher5d-ProDMP-v0")


def test_make_vec_matches_single_envs(fresh):
    refs = [_reference("mp3rl/PointReach-v0", "prodmp", 10, {}, seed) for seed in (3, 4)]
    for mode in ("sync", "async"):
        got = fresh["vec_" + mode]
        assert got["obs0"] == [r["obs0"] for r in refs]
        # same action for both: np.linspace(-0.5, 0.5, n)
        for i, seed in enumerate((3, 4)):
            env = E.make("mp3rl/PointReach-v0", mp="prodmp", replan_every=10)
            env.reset(seed=seed)
            _, reward, _, _, _ = env.step(np.linspace(-0.5, 0.5, env.action_space.shape[0]))
            assert got["rewards"][i] == reward


def test_catalog_matches_the_task_modules(monkeypatch):
    from mp3rl.envs.primitives import MP_TYPES

    catalog = {e.env_id for e in R.CATALOG}
    extra = set(E.list_tasks()) - catalog  # tests may register plugin tasks, never from the package's modules
    assert catalog <= set(E.list_tasks())
    assert not any(str(E.task_spec(i).entry_point).startswith("mp3rl.envs.") for i in extra), extra
    assert sorted(R.BLACK_BOX_VARIANTS.values()) == sorted(MP_TYPES)
    for entry in R.CATALOG:  # the task modules registered their ids with the catalog's T and k
        spec = E.task_spec(entry.env_id)
        assert (spec.entry_point, spec.max_episode_steps, spec.kwargs, spec.group, spec.experiment) == entry[1:6]
        assert R.default_replan_every(entry.env_id) == R._default_k(spec) == entry.replan_every
        assert gym.spec(entry.env_id).entry_point == entry.entry_point
        module = importlib.import_module(entry.entry_point.split(":")[0])
        assert module.EPISODE_STEPS == entry.max_episode_steps
    # the catalog is the one home of T and k: a catalog id registered by hand, or a module's own k, is refused
    spec = E.task_spec("mp3rl/Reacher5d-v0")
    monkeypatch.delitem(R._TASKS, "mp3rl/Reacher5d-v0")
    with pytest.raises(ValueError, match="is a task of mp3rl.envs.registry.CATALOG"):
        R.register_task(spec)
    own_k = {"replan": {"segment": {"replan_every": 30}}}
    with pytest.raises(ValueError, match="sets replan_every; the default k is the CATALOG's"):
        R.register_catalog_tasks("mp3rl.envs.tasks.reacher5d:Reacher5dEnv", own_k)
    with pytest.raises(ValueError, match="CATALOG gives replan_every None but the module's mp_defaults have a"):
        R.register_catalog_tasks("mp3rl.envs.tasks.beer_pong:BeerPongEnv", {"replan": {}})


def test_every_task_and_variant_names_its_appendix_f_experiment():
    from mp3rl.algorithms.presets import PRESETS

    expected = {
        "PointReach": "test",
        "Reacher5d": "reacher5d",
        "BoxPushing": "box_pushing",
        "HopperJump": "hopper_jump",
    }
    expected |= {"BeerPong": "beer_pong", "TableTennis": "table_tennis", "MetaWorld-": "metaworld"}
    catalog = {e.env_id for e in R.CATALOG}
    checked = 0
    for env_id in R.env_ids():  # step-based and MP variant ids of the catalog (tests may register plugin tasks)
        if (R.variant_info(env_id).task if R.variant_info(env_id) else env_id) not in catalog:
            continue
        stem = next(s for s in expected if env_id.startswith("mp3rl/" + s))
        assert R.task_experiment(env_id) == expected[stem] and expected[stem] in PRESETS, env_id
        checked += 1
    assert checked == 65 + 3 * 65 + 64
    assert R.task_experiment("mp3rl/BoxPushingGoalSwitch-ProDMPReplan-v0") == "box_pushing"
    assert R.task_spec("mp3rl/MetaWorld-reach-v3").experiment == "metaworld"
    with pytest.raises(KeyError, match="unknown env id 'CartPole-v1'"):
        R.task_experiment("CartPole-v1")
    # a task outside the paper's tables has none; the test and metaworld groups are one table each
    assert R.TaskSpec("x/Free-v0", "m:C", 10).experiment is None
    assert R.TaskSpec("x/Line-v0", "m:C", 10, group="test").experiment == "test"


def test_a_misspelt_task_module_fails_loudly(monkeypatch):
    monkeypatch.setattr(R, "TASK_MODULES", R.TASK_MODULES + ("mp3rl.envs.tasks.reacher5",))
    monkeypatch.setattr(R, "_loaded", False)
    with pytest.raises(ModuleNotFoundError, match="mp3rl.envs.tasks.reacher5"):
        R.list_tasks()


def test_a_task_module_without_catalog_entries_is_refused():
    with pytest.raises(ValueError, match="CATALOG has no task of entry point 'mp3rl.envs.tasks.nope:Env'"):
        R.register_catalog_tasks("mp3rl.envs.tasks.nope:Env", {})


def test_cli_envs_lists_step_based_and_mp_ids(capsys):
    from mp3rl.platform.cli import main

    assert main(["envs", "--group", "paper"]) == 0
    lines = capsys.readouterr().out.splitlines()
    names = [ln.split()[0] for ln in lines]
    assert names.index("mp3rl/BoxPushingDense-v0") + 1 == names.index("mp3rl/BoxPushingDense-DMP-v0")
    row = lines[names.index("mp3rl/BoxPushingDense-ProDMPReplan-v0")]
    assert "replanning every k=25" in row and "T=100" in row
    assert not any("MetaWorld" in n for n in names)
    assert set(names) == set(R.env_ids("paper"))
    assert main(["envs", "--kind", "mp", "--group", "metaworld"]) == 0
    assert len(capsys.readouterr().out.splitlines()) == 50 * 4


@pytest.mark.full
def test_every_registered_id_makes_resets_and_steps():
    for env_id in R.env_ids():
        env = gym.make(env_id)
        env.reset(seed=0)
        space = env.action_space
        env.step(np.clip(np.zeros(space.shape), space.low, space.high))
        env.close()

"""Sweep validation: the bad-input corpus, the shipped sweep files, trial expansion."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from mp3rl.platform import cli
from mp3rl.platform.sweep_spec import SweepError, validate_sweep

HERE = Path(__file__).resolve().parent
BAD = sorted((HERE / "bad_sweeps").glob("*.yaml"))
REPO = HERE.parent.parent
SWEEPS = sorted((REPO / "sweeps").rglob("*.yaml"))


def _expected_field(path: Path) -> str:
    first = path.read_bytes().split(b"\n", 1)[0].decode()  # the rest may be binary garbage (not_utf8.yaml)
    assert first.startswith("# expect-field: "), path
    return first.split(": ", 1)[1].strip()


def test_corpus_is_large_enough():
    assert len(BAD) >= 20


def test_every_paper_experiment_has_a_sweep_file():
    names = {p.stem for p in SWEEPS}
    assert {
        "demo",
        "reacher5d_dense",
        "reacher5d_sparse",
        "box_pushing_dense",
        "box_pushing_sparse",
        "box_pushing_goal_switching",
        "hopper_jump",
        "beer_pong",
        "table_tennis",
        "table_tennis_goal_switch",
        "table_tennis_wind",
        "metaworld50",
        "ablation_planning_horizon",
    } <= names


def test_metaworld_sweep_is_table3_on_all_50_tasks_with_20_seeds():
    from mp3rl.envs.metaworld_tasks import METAWORLD_50
    from mp3rl.platform.sweep_spec import load_sweep_file

    sweep = load_sweep_file(REPO / "sweeps" / "metaworld50.yaml")
    assert {t.task for t in sweep.trials} == set(METAWORLD_50) and len(METAWORLD_50) == 50
    assert {t.algorithm for t in sweep.trials} == {"ppo", "ndp", "trpl", "sac", "es", "mp3", "mp3-bb-ppo", "mp3-bb"}
    assert {t.seed for t in sweep.trials} == set(range(20))


def test_ablation_sweep_is_figure7_grid():
    from mp3rl.platform.sweep_spec import load_sweep_file

    sweep = load_sweep_file(REPO / "sweeps" / "ablation_planning_horizon.yaml")
    grid = {(t.grid["replan_every"], t.grid["num_basis"]) for t in sweep.trials}
    assert grid == {(k, n) for k in (1, 2, 5, 10, 25, 50, 100) for n in range(7)}
    assert len(sweep.trials) == 49 * 2 * 10
    assert sweep.spec.evaluation.episodes == 20  # caption: "ten random seeds and 20 contexts per seed"


@pytest.fixture
def nothing_may_start(monkeypatch):
    """Any attempt to start Ray or open MLflow fails the test."""
    import mlflow.tracking
    import ray

    def forbidden(*args, **kwargs):
        raise AssertionError("a rejected sweep must not start Ray or MLflow")

    monkeypatch.setattr(ray, "init", forbidden)
    monkeypatch.setattr(mlflow.tracking, "MlflowClient", forbidden)


@pytest.mark.parametrize("path", BAD, ids=[p.stem for p in BAD])
@pytest.mark.parametrize("command", ["validate", "sweep"])
def test_bad_sweep_rejected(path, command, workdir, nothing_may_start, capsys):
    code = cli.main([command, str(path)])
    err = capsys.readouterr().err
    assert code == 2
    assert f": {_expected_field(path)}: " in err, err
    assert len(err.strip().splitlines()) == 1, f"not one line: {err}"
    assert "Traceback" not in err
    assert list(workdir.iterdir()) == [], "a rejected sweep wrote files"


def test_yaml_syntax_error_is_one_line_with_line_and_column(workdir, nothing_may_start, capsys):
    # invalid_yaml.yaml: line 3 opens "[" that is never closed; the parser stops at the end (line 4, column 1)
    assert cli.main(["validate", str(HERE / "bad_sweeps" / "invalid_yaml.yaml")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith(
        "(file): not valid YAML at line 4, column 1: expected ',' or ']', but got '<stream end>' "
        "(while parsing a flow sequence at line 3, column 8)"
    ), err
    bad = workdir / "indent.yaml"
    bad.write_text("name: x\n  tasks: [a]\n")  # an indented key under a scalar
    assert cli.main(["validate", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith("(file): not valid YAML at line 2, column 8: mapping values are not allowed here"), err


def test_binary_garbage_is_exit_2_one_line(workdir, nothing_may_start, capsys):
    import random

    rng = random.Random(0)
    garbage = workdir / "garbage.yaml"
    garbage.write_bytes(bytes([0xC3, 0x28]) + bytes(rng.randrange(256) for _ in range(4096)))
    for command in ("validate", "sweep"):
        assert cli.main([command, str(garbage)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("mp3rl: error: ") and "Traceback" not in err, err
        assert "(file): not UTF-8 text (byte 0xc3 at offset 0)" in err
    nul = workdir / "nul.yaml"
    nul.write_bytes(b"name: x\ntasks: [\x00]\n")  # valid UTF-8, but a control character YAML does not allow
    assert cli.main(["validate", str(nul)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not valid YAML at line 2, column 9: character #x0000 is not allowed" in err
    garbage.unlink(), nul.unlink()
    assert list(workdir.iterdir()) == []


def test_bad_sweep_exit_status_of_the_installed_command(workdir):
    """The real executable in a fresh process: exit 2, field named, no Ray started, nothing written."""
    exe = Path(sys.executable).parent / "mp3rl"
    for name in ("budget_negative", "unknown_task", "unknown_override_key"):
        path = HERE / "bad_sweeps" / f"{name}.yaml"
        proc = subprocess.run(
            [str(exe), "sweep", str(path)],
            capture_output=True,
            text=True,
            timeout=120,
            env={**os.environ, "RAY_ADDRESS": ""},
        )
        assert proc.returncode == 2, proc.stderr
        assert _expected_field(path) in proc.stderr
        assert "Started a local Ray instance" not in proc.stderr + proc.stdout
    assert list(workdir.iterdir()) == []


def test_train_flags_rejected_with_flag_name(workdir, nothing_may_start, capsys):
    code = cli.main(["train", "--algorithm", "test-linear", "--task", "mp3rl/PlatformTestLine-v0", "--env-steps", "-5"])
    assert code == 2 and "--env-steps" in capsys.readouterr().err
    code = cli.main(
        [
            "train",
            "--algorithm",
            "test-linear",
            "--task",
            "mp3rl/PlatformTestLine-v0",
            "--env-steps",
            "100",
            "--set",
            "num_sample=3",
        ]
    )
    assert code == 2 and "--set num_sample" in capsys.readouterr().err
    code = cli.main(["train", "--algorithm", "nope", "--task", "mp3rl/PlatformTestLine-v0", "--env-steps", "100"])
    err = capsys.readouterr().err
    assert code == 2 and "--algorithm" in err and "test-linear" in err
    assert list(workdir.iterdir()) == []


def _doc(**changes):
    doc = {
        "name": "x",
        "tasks": ["mp3rl/PlatformTestLine-v0"],
        "algorithms": [{"algorithm": "test-linear"}],
        "seeds": 2,
        "budget": {"env_steps": 400},
    }
    doc.update(changes)
    return doc


def test_expansion_grid_labels_and_ids():
    sweep = validate_sweep(
        _doc(
            algorithms=[
                {
                    "algorithm": "test-linear",
                    "label": "lin",
                    "grid": {"num_samples": [8, 16], "learning_rate": [0.1, 0.2]},
                },
                {"algorithm": "test-linear"},
            ],
            seeds=[3, 5],
        )
    )
    trials = sweep.trials
    assert len(trials) == (4 + 1) * 2
    assert [t.trial_id for t in trials] == [f"t{i:04d}" for i in range(10)]
    assert trials[0].label == "lin num_samples=8,learning_rate=0.1"
    assert trials[0].grid == {"num_samples": 8, "learning_rate": 0.1}
    assert trials[0].overrides == {"num_samples": 8, "learning_rate": 0.1}
    assert trials[-1].label == "test-linear" and trials[-1].grid == {}
    assert {t.seed for t in trials} == {3, 5}
    assert sweep.total_env_steps == 10 * 400
    assert trials[0].run_name == "lin num_samples=8,learning_rate=0.1/mp3rl/PlatformTestLine-v0/seed3"


def test_group_expands_to_its_ids():
    sweep = validate_sweep(_doc(tasks=["test", "mp3rl/PlatformTestLine-v0"], seeds=1))
    from mp3rl.envs import list_tasks

    assert [t.task for t in sweep.trials] == list_tasks("test")


def test_group_metaworld_is_the_50_tasks_in_meta_worlds_order_as_metaworld50():
    from mp3rl.envs.metaworld_tasks import METAWORLD_50

    for group in ("metaworld", "metaworld50"):
        sweep = validate_sweep(_doc(tasks=[group], algorithms=[{"algorithm": "mp3-bb"}], seeds=1))
        assert [t.task for t in sweep.trials] == list(METAWORLD_50)


def _real(entry):
    return _doc(tasks=["mp3rl/PointReachGoalSwitch-v0"], algorithms=[{"algorithm": "mp3-bb"}, entry], seeds=1)


@pytest.mark.parametrize(
    "entry,field,message",
    [
        (
            {"algorithm": "ppo", "overrides": {"lr": "fast"}},
            "overrides.lr",
            "PPOConfig.lr must be a number, got 'fast'",
        ),
        ({"algorithm": "ppo", "grid": {"lr": [1e-3, -0.1]}}, "grid.lr", "PPOConfig.lr must be > 0, got -0.1"),
        (
            {"algorithm": "ppo", "overrides": {"hidden_layers": [8, "a"]}},
            "overrides.hidden_layers[1]",
            "PPOConfig.hidden_layers[1] must be an int, got 'a'",
        ),
        (
            {"algorithm": "ppo", "overrides": {"learning_rate": 0.1}},
            "overrides.learning_rate",
            "unknown config key(s) ['learning_rate']; allowed: ['activation', ",
        ),
        (
            {"algorithm": "mp3", "overrides": {"tracking_error_threshold": 0.1, "replan_on_obs_change": "target"}},
            "overrides.replan_on_obs_change",
            "PointReachEnv has no observation group 'target'; its groups: ['goal']",
        ),
        (
            {"algorithm": "mp3", "overrides": {"lr": 1e-3}, "grid": {"gamma": [2.0]}},
            "grid.gamma",
            "must be in [0.0, 1.0]",
        ),
    ],
)
def test_a_bad_override_names_its_exact_key(entry, field, message):
    # the path comes from the config error's loc (pydantic's field path), not from the message text
    with pytest.raises(SweepError) as info:
        validate_sweep(_real(entry))
    assert info.value.field == f"algorithms[1].{field}"
    assert message in str(info.value) and "for task mp3rl/PointReachGoalSwitch-v0" in str(info.value)
    if "unknown" in message:
        assert "'num_samples'" in str(info.value)  # the allowed keys are listed


def test_error_is_a_value_error_naming_the_field():
    with pytest.raises(SweepError) as info:
        validate_sweep(_doc(budget={"env_steps": -1}))
    assert info.value.field == "budget.env_steps"


@pytest.mark.parametrize("path", SWEEPS, ids=[str(p.relative_to(REPO / "sweeps")) for p in SWEEPS])
def test_shipped_sweep_files_validate_and_state_their_cost(path):
    from mp3rl.platform.sweep_spec import load_sweep_file

    sweep = load_sweep_file(path)
    assert sweep.spec.estimate.total_env_steps == sweep.total_env_steps
    assert sweep.spec.estimate.cpu_hours is not None and sweep.spec.estimate.cpu_hours > 0


def test_a_different_sweep_under_an_existing_name_is_refused(workdir, nothing_may_start, capsys):
    import yaml

    (workdir / "runs" / "bad").mkdir(parents=True)
    (workdir / "runs" / "bad" / "sweep.yaml").write_text(yaml.safe_dump({"spec": {"name": "bad", "other": 1}}))
    path = workdir / "s.yaml"
    path.write_text(yaml.safe_dump(_doc(name="bad")))
    assert cli.main(["sweep", str(path)]) == 2
    assert ": name: a different sweep named 'bad' already ran" in capsys.readouterr().err
    assert sorted(p.name for p in workdir.rglob("*")) == ["bad", "runs", "s.yaml", "sweep.yaml"]


@pytest.mark.parametrize("host", ["0.0.0.0", "192.168.1.7", "::", "example.org"])
def test_ui_refuses_a_non_loopback_host(host, workdir, nothing_may_start, monkeypatch, capsys):
    import subprocess as sp

    def no_server(*args, **kwargs):
        raise AssertionError("a refused --host must not start the UI")

    monkeypatch.setattr(sp, "Popen", no_server)
    assert cli.main(["ui", "--host", host]) == 2
    err = capsys.readouterr().err
    assert "--host" in err and repr(host) in err and "loopback" in err
    assert list(workdir.iterdir()) == []


@pytest.mark.parametrize("host", ["localhost", "127.0.0.1", "127.3.4.5", "::1"])
def test_ui_accepts_a_loopback_host(host):
    assert cli.is_loopback(host)


@pytest.fixture
def ray_may_not_start(nothing_may_start, monkeypatch):
    """Also forbids the driver's own Ray start (``ray.init`` is skipped when another test already started Ray)."""
    from mp3rl.platform import tune_sweep

    def forbidden():
        raise AssertionError("resume must reject its input before starting Ray")

    monkeypatch.setattr(tune_sweep, "init_ray", forbidden)


def test_resume_of_an_unknown_sweep_fails_before_ray(workdir, ray_may_not_start, capsys):
    (workdir / "runs").mkdir()
    assert cli.main(["resume", "nope"]) == 2
    err = capsys.readouterr().err
    assert "NAME" in err and "no sweep 'nope'" in err and "known sweeps: (none)" in err
    assert sorted(p.name for p in workdir.rglob("*")) == ["runs"]


def test_resume_of_a_sweep_without_tune_state_fails_before_ray(workdir, ray_may_not_start, capsys):
    import yaml

    run_dir = workdir / "runs" / "x"
    run_dir.mkdir(parents=True)
    spec = validate_sweep(_doc()).spec
    (run_dir / "sweep.yaml").write_text(yaml.safe_dump({"spec": spec.model_dump(mode="json")}))
    assert cli.main(["resume", "x"]) == 2
    err = capsys.readouterr().err
    assert "NAME" in err and "has no Tune state" in err
    assert sorted(p.name for p in workdir.rglob("*")) == ["runs", "sweep.yaml", "x"]


# ---- event-triggered replanning as a sweep axis ---------------------------------------------------------------


def _trigger_doc(algorithms):
    return {
        "name": "x",
        "tasks": ["mp3rl/PointReachGoalSwitch-v0"],
        "algorithms": algorithms,
        "seeds": 1,
        "budget": {"env_steps": 400},
    }


def test_trigger_grid_gives_distinct_labels_env_kwargs_and_tags():
    from mp3rl import envs
    from mp3rl.platform import algorithm_catalog
    from mp3rl.platform.sweep_spec import replan_trigger

    sweep = validate_sweep(
        _trigger_doc(
            [
                {
                    "algorithm": "mp3",
                    "label": "MP3",
                    "overrides": {"replan_every": 50},
                    "grid": {"replan_on_obs_change": [None, "goal", [4, 5]]},
                },
                {
                    "algorithm": "mp3",
                    "label": "MP3 err",
                    "overrides": {"replan_every": 50, "max_plans": 3},
                    "grid": {"tracking_error_threshold": [0.05, 0.2]},
                },
                {"algorithm": "mp3-bb", "label": "BB"},
                {"algorithm": "ppo", "label": "PPO"},
            ]
        )
    )
    labels = [t.label for t in sweep.trials]
    assert labels == [
        "MP3 replan_on_obs_change=None",
        "MP3 replan_on_obs_change=goal",
        "MP3 replan_on_obs_change=[4, 5]",
        "MP3 err tracking_error_threshold=0.05",
        "MP3 err tracking_error_threshold=0.2",
        "BB",
        "PPO",
    ]
    expected = [
        "fixed: k=50",
        "event: replan_on_obs_change=goal, k=50",
        "event: replan_on_obs_change=[4, 5], k=50",
        "event: tracking_error_threshold=0.05, k=50, max_plans=3",
        "event: tracking_error_threshold=0.2, k=50, max_plans=3",
        "black-box",
        None,
    ]
    for trial, tag in zip(sweep.trials, expected):
        config = algorithm_catalog.resolve_config(trial.algorithm, trial.task, trial.overrides)
        kwargs = algorithm_catalog.env_kwargs(trial.algorithm, config)
        assert replan_trigger(trial.task, kwargs) == tag, trial.label
        if tag is None:
            continue
        # what the env is built with: the trial's triggers and nothing else (the task's defaults stay)
        segment = envs.make(trial.task, **kwargs).resolved_config["segment"]
        for key in ("replan_on_obs_change", "tracking_error_threshold", "max_plans"):
            assert segment[key] == trial.overrides.get(key), (trial.label, key)
        assert segment["replan_every"] == (None if trial.algorithm == "mp3-bb" else 50)


def test_trigger_tag_counts_the_tasks_own_plan_limit(monkeypatch):
    from types import SimpleNamespace

    import mp3rl.envs
    from mp3rl.platform.sweep_spec import replan_trigger

    # a task whose replanning defaults limit the plans (as fancy_gym's table tennis: at most 3)
    defaults = {"black_box": {"segment": {}}, "replan": {"segment": {"replan_every": 50, "max_plans": 3}}}
    monkeypatch.setattr(mp3rl.envs, "task_spec", lambda task: SimpleNamespace(mp_defaults=defaults))
    assert replan_trigger("any", {"mp": {}, "replan_every": 50}) == "fixed: k=50, max_plans=3"
    assert (
        replan_trigger(
            "any", {"mp": {}, "replan_every": 25, "segment": {"max_plans": 2, "tracking_error_threshold": 0.1}}
        )
        == "event: tracking_error_threshold=0.1, k=25, max_plans=2"
    )
    assert replan_trigger("any", {"mp": {}, "replan_every": None}) == "black-box"  # black-box defaults: no limit
    assert replan_trigger("any", {}) is None  # step-based


@pytest.mark.parametrize("algorithm", ["mp3-bb", "mp3-bb-ppo", "es", "cmore"])
@pytest.mark.parametrize(
    "key,value", [("replan_on_obs_change", "goal"), ("tracking_error_threshold", 0.1), ("max_plans", 2)]
)
def test_black_box_methods_refuse_replanning_keys(algorithm, key, value):
    with pytest.raises(SweepError) as info:
        validate_sweep(_trigger_doc([{"algorithm": algorithm, "overrides": {key: value}}]))
    assert info.value.field == f"algorithms[0].overrides.{key}"
    assert "one decision per episode" in str(info.value) and "cut its episodes after the first segment" in str(
        info.value
    )


# ---- resources against the cluster ----------------------------------------------------------------------------


def test_sweep_larger_than_the_cluster_is_refused_before_it_starts(ray_address, workdir, capsys):
    """The session's Ray has 2 CPUs; a trial of 3.5 CPUs could never be placed (Tune would wait forever)."""
    import yaml

    doc = _doc(resources={"rollout_actors": 2, "cpus_per_actor": 1.0, "learner_cpus": 1.5})
    path = workdir / "big.yaml"
    path.write_text(yaml.safe_dump(doc))
    assert cli.main(["sweep", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert (
        "resources: one trial needs 3.5 CPUs (driver_cpus 0 + learner_cpus 1.5 + rollout_actors 2 x "
        "cpus_per_actor 1) but the Ray cluster has 2 CPUs"
    ) in err
    assert [p.name for p in workdir.iterdir()] == ["big.yaml"]  # no MLflow store, no run folder


def test_cluster_fit_rules():
    from mp3rl.platform.ray_cluster import check_cluster_fits

    def check(nodes, **resources):
        check_cluster_fits(validate_sweep(_doc(resources=resources)), cpus=nodes)

    check([2.0], rollout_actors=1, cpus_per_actor=1.0, learner_cpus=1.0)  # exactly fits
    check([1.0, 1.0, 1.0], rollout_actors=2, cpus_per_actor=1.0, learner_cpus=1.0)  # PACK may spread over nodes
    with pytest.raises(SweepError, match=r"needs 2.5 CPUs .* but the Ray cluster has 2 CPUs on 2 nodes \(largest 1\)"):
        check([1.0, 1.0], rollout_actors=1, cpus_per_actor=1.0, learner_cpus=1.5)
    with pytest.raises(
        SweepError,
        match="a 3-CPU actor of the trial fits on no node: the Ray cluster has 4 CPUs on "
        r"2 nodes \(largest 2\)",
    ):
        check([2.0, 2.0], cpus_per_actor=3.0, learner_cpus=0.5)
    with pytest.raises(SweepError) as info:
        check([2.0, 2.0], rollout_actors=2, cpus_per_actor=1.0, learner_cpus=1.0, placement_strategy="STRICT_PACK")
    assert info.value.field == "resources.placement_strategy" and "(3 CPUs" in str(info.value)
    with pytest.raises(SweepError, match="each of the trial's 3 actors on its own node but the Ray cluster has 2"):
        check([4.0, 4.0], rollout_actors=2, placement_strategy="STRICT_SPREAD")


def test_a_sweep_copy_saved_before_a_key_was_added_is_still_the_same_sweep():
    """``runs/NAME/sweep.yaml`` written by a version without ``evaluation.overlap``: read through today's schema it
    equals the same file validated today, so rerunning the file continues the sweep instead of refusing it as a
    different one; a copy that no longer validates is a different sweep."""
    from mp3rl.platform.tune_sweep import _saved_spec

    spec = validate_sweep(
        {
            "name": "old",
            "tasks": ["mp3rl/PointReach-v0"],
            "algorithms": [{"algorithm": "mp3"}],
            "seeds": 1,
            "budget": {"env_steps": 1000},
        }
    ).spec
    saved = spec.model_dump(mode="json")
    del saved["evaluation"]["overlap"]
    assert saved != spec.model_dump(mode="json")
    assert _saved_spec({"spec": saved}) == spec.model_dump(mode="json")
    assert _saved_spec({"spec": {**saved, "seeds": "many"}}) is None

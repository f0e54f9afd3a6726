"""The env steps each variant of a sweep reaches for its budget, and the warning where they end unequal."""

from __future__ import annotations

from mp3rl.platform import cli
from mp3rl.platform.budget_reach import reaches, unequal_budget_warnings
from mp3rl.platform.sweep_spec import validate_sweep

TASKS = ["mp3rl/MetaWorld-reach-v3", "mp3rl/MetaWorld-drawer-close-v3"]


def _doc(budget: int) -> dict:
    return {
        "name": "unequal",
        "tasks": TASKS,
        "algorithms": [
            {"algorithm": "mp3-bb", "label": "MP3-BB"},
            {"algorithm": "ppo", "label": "PPO"},
            {"algorithm": "mp3", "label": "MP3", "grid": {"replan_every": [100, 250]}},
        ],
        "seeds": 2,
        "budget": {"env_steps": budget},
    }


def test_reached_env_steps_are_the_ones_a_real_sweep_of_these_variants_ended_at():
    """A sweep of exactly these variants (table 3 presets, default resources, budget 8,000) ran to 8,000 (MP3-BB),
    12,800 (MP3, k = 100) and 16,000 env steps (PPO; MP3, k = 250): its MLflow runs' last steps."""
    reached = {(r.label, r.task): r.reached for r in reaches(validate_sweep(_doc(8000)))}
    for task in TASKS:
        assert reached[("MP3-BB", task)] == 8000
        assert reached[("MP3 replan_every=100", task)] == 12800
        assert reached[("PPO", task)] == 16000
        assert reached[("MP3 replan_every=250", task)] == 16000
    assert all(r.exact for r in reaches(validate_sweep(_doc(8000))))  # k = 100 and 250 divide T = 500


def test_the_warning_names_every_variants_reached_steps_and_a_budget_that_ends_them_equal():
    (line,) = unequal_budget_warnings(validate_sweep(_doc(8000)))  # both tasks alike: one line
    assert line.startswith("budget.env_steps: ")
    assert f"on {TASKS[0]} and 1 more task:" in line
    assert "MP3-BB 8,000, PPO 16,000, MP3 replan_every=100 12,800, MP3 replan_every=250 16,000 env steps" in line
    assert "as of 8,000 env steps" in line and "A budget of 32,000" in line
    assert unequal_budget_warnings(validate_sweep(_doc(32000))) == []
    assert {r.reached for r in reaches(validate_sweep(_doc(32000)))} == {32000}


def test_a_small_difference_is_no_warning():
    """Within the tolerance: PPO's 16,000-step iterations against SAC's 1,000-step ones for a budget of 1,000,000
    end at 1,008,000 and 1,000,000 env steps (0.8% apart)."""
    doc = {**_doc(1_000_000), "algorithms": [{"algorithm": "ppo"}, {"algorithm": "sac"}]}
    reached = {r.label: r.reached for r in reaches(validate_sweep(doc))}
    assert reached == {"ppo": 1_008_000, "sac": 1_000_000}
    assert unequal_budget_warnings(validate_sweep(doc)) == []


def test_validate_prints_the_warning_and_still_accepts_the_file(tmp_path, capsys):
    import yaml

    path = tmp_path / "unequal.yaml"
    path.write_text(yaml.safe_dump(_doc(8000)))
    assert cli.main(["validate", str(path)]) == 0
    err = capsys.readouterr().err
    assert err.count("mp3rl: warning: budget.env_steps:") == 1 and "MP3 replan_every=100 12,800" in err

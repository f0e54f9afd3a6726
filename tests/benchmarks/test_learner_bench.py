"""``mp3rl bench learner``: the FLOP count of its floor, and a smoke run of one row through ``main``."""

from __future__ import annotations

import pytest

from mp3rl.platform.bench import learner


def test_mlp_flops_counts_forward_and_the_gradients_the_pass_needs():
    layers = [(3, 4), (4, 2)]  # 12 and 8 multiply-adds per row
    assert learner.mlp_flops(layers, 10, "none") == 2 * 10 * (12 + 8)
    # weight gradients of both layers, input gradient of the second only (the first layer's input is data)
    assert learner.mlp_flops(layers, 10, "full") == 2 * 10 * (12 + 8) + 2 * 10 * (12 + 2 * 8)
    assert learner.mlp_flops(layers, 10, "input") == 2 * 2 * 10 * (12 + 8)


def test_update_flops_follow_the_config():
    _, ppo = learner.build("ppo", "mp3rl/PointReach-v0", quick=False)
    _, ppo_quick = learner.build("ppo", "mp3rl/PointReach-v0", quick=True)  # one epoch of each network
    n = ppo.config.num_samples
    policy, critic = learner._linears(ppo.policy), learner._linears(ppo.critic)
    per_epoch = learner.mlp_flops(policy, n, "full") + learner.mlp_flops(critic, n, "full")
    fixed = 2 * learner.mlp_flops(policy, n, "none") + 2 * learner.mlp_flops(critic, n, "none")
    assert learner.update_flops(ppo_quick, n) == fixed + per_epoch
    assert learner.update_flops(ppo, n) == fixed + ppo.config.epochs * per_epoch  # epochs == epochs_critic here
    _, sac = learner.build("sac", "mp3rl/PointReach-v0", quick=True)
    steps, b = sac.config.updates_per_iteration, sac.config.batch_size
    pi, q = learner._linears(sac.policy), learner._linears(sac.q[0])
    per_step = (
        learner.mlp_flops(pi, b, "none")  # pi(s') for the target
        + 2 * learner.mlp_flops(q, b, "none")  # both target critics
        + 2 * learner.mlp_flops(q, b, "full")  # the critic loss
        + learner.mlp_flops(pi, b, "full")  # the policy loss ...
        + 2 * learner.mlp_flops(q, b, "input")  # ... through both critics, their weights left out
    )
    assert steps == 20 and learner.update_flops(sac, 0) == steps * per_step


def test_one_quick_row_prints_its_figures(capsys):
    assert learner.main(["--quick", "--rounds", "1", "--only", "mp3-bb-reacher5d"]) == 0
    out = capsys.readouterr().out
    figures = {line.split()[1]: float(line.split()[2]) for line in out.splitlines() if line.startswith("FIGURE ")}
    assert set(figures) == {"learner.mp3-bb-reacher5d.update_over_plain", "learner.mp3-bb-reacher5d.update_over_floor"}
    assert all(value > 0 for value in figures.values())
    assert "mp3-bb-reacher5d" in out and "matmul rate" in out


def test_unknown_row_is_named():
    with pytest.raises(SystemExit, match="no-such-row"):
        learner.main(["--only", "no-such-row"])

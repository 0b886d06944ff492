"""The experiments' seed counts against the verdict rule that reads them."""
from __future__ import annotations

import pytest

from elsllm_rl.experiments.claims import MIN_SEEDS, seeds_for_family
from elsllm_rl.experiments.specs import EXPERIMENTS, SPLIT_AGENTS, SPLIT_TASKS, seeds_for


@pytest.mark.parametrize("budget", ["cpu", "paper"])
def test_every_cell_a_verdict_reads_has_the_seeds_its_family_can_call(budget):
    for name, exp in EXPERIMENTS.items():
        if name == "fig7" and budget == "cpu":  # inconclusive by budget alone (0.2% of the paper's frames)
            assert exp.seeds[budget] == 3
            continue
        for env in exp.envs[budget]:
            for agent in exp.agents:
                n = len(seeds_for(budget, name, env, agent))
                assert n >= max(MIN_SEEDS, seeds_for_family(exp.family_size(budget))), (name, env, agent)


def test_figure6s_split_tasks_take_ten_seeds_for_the_four_compared_agents_only():
    for env in SPLIT_TASKS:
        assert len(seeds_for("cpu", "fig6", env, "elsllm")) == 10
        assert len(seeds_for("cpu", "fig6", env, "dtqn")) == 7
    assert len(seeds_for("cpu", "fig6", "Unlock", "elsllm")) == 7
    assert len(seeds_for("cpu", "fig6rgb", "RedBlueDoors-6x6", "elsllm")) == 5  # only Figure 6 splits
    assert {"ppo", "lstm_ppo", "helm", "elsllm", "elsllm_random_lm", "elsllm_zero_belief"} == SPLIT_AGENTS
    # the pre-training controls have the seeds of the ELSLLM cells they are set against
    for env in EXPERIMENTS["pretraining"].envs["cpu"]:
        for control in EXPERIMENTS["pretraining"].agents:
            assert seeds_for("cpu", "pretraining", env, control) == seeds_for("cpu", "fig6", env, "elsllm")
    for env in EXPERIMENTS["pretrainingrgb"].envs["cpu"]:
        rgb = seeds_for("cpu", "fig6rgb", env, "elsllm")
        assert seeds_for("cpu", "pretrainingrgb", env, "elsllm_zero_belief") == rgb
    assert seeds_for("smoke", "fig6", "FourRooms", "elsllm") == [0]

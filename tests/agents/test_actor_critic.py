from __future__ import annotations

from types import SimpleNamespace

import pytest
import torch

from elsllm_rl.agents import get_agent, make_agent_env
from elsllm_rl.run import load_config


@pytest.mark.parametrize("agent", ["ppo", "lstm_ppo"])
def test_sb3_heads_are_two_tanh_layers_of_64_with_sb3s_gains(agent):
    cfg = load_config([f"agent={agent}", "env=DoorKey-5x5", "env_options={obs_mode: symbolic}", "features=32",
                       "lstm_hidden=16", "heads=sb3"])
    env = make_agent_env(cfg, 2, 0)
    net = get_agent(agent).build(env, SimpleNamespace(**cfg))
    for head, out in ((net.operator.get_policy_head(), 7), (net.operator.get_value_head(), 1)):
        layers = [m for m in head.modules() if isinstance(m, torch.nn.Linear)]
        assert [m.out_features for m in layers] == [64, 64, out]
        assert sum(isinstance(m, torch.nn.Tanh) for m in head.modules()) == 2
        assert not any(isinstance(m, torch.nn.LayerNorm) for m in head.modules())
        # orthogonal: W W^T = gain^2 I on the smaller side
        w = layers[1].weight
        torch.testing.assert_close(w @ w.T, 2.0 * torch.eye(64), atol=1e-4, rtol=0)
        last = layers[-1].weight
        gain = 0.01 if out == 7 else 1.0
        torch.testing.assert_close(last @ last.T, gain**2 * torch.eye(out), atol=1e-6, rtol=0)
    td = env.reset()
    out = net.policy(td)
    assert out["logits"].shape == (2, 7)
    with pytest.raises(ValueError, match="heads must be one of helm, sb3"):
        load_config(["heads=cleanrl"])

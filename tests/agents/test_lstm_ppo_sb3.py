"""Our LSTM-PPO with SB3-contrib RecurrentPPO's choices is its network: the same weights give
the same logits and values (fixture: ``tests/fixtures/sb3/make_fixture.py``, issue 48)."""
from __future__ import annotations

import pathlib
from types import SimpleNamespace

import torch
from tensordict import TensorDict
from torchrl.modules import set_recurrent_mode

from elsllm_rl.agents import get_agent, make_agent_env
from elsllm_rl.run import load_config

FIXTURE = pathlib.Path(__file__).parents[1] / "fixtures" / "sb3" / "recurrent_ppo_policy.pt"
#: our options for SB3's MlpLstmPolicy (docs/training.md)
SB3_CHOICES = ["encoder=flat", "lstm_skip=false", "lstm_shared=false", "heads=sb3"]


def _load_sb3_weights(net, sb3: dict[str, torch.Tensor]) -> None:
    """SB3's lstm_actor / mlp_extractor.policy_net / action_net into our actor head,
    lstm_critic / mlp_extractor.value_net / value_net into our critic head."""
    for head, lstm, mlp, out in ((net.operator.get_policy_head(), "lstm_actor", "policy_net", "action_net"),
                                 (net.operator.get_value_head(), "lstm_critic", "value_net", "value_net")):
        (ours_lstm,) = [m for m in head.modules() if isinstance(m, torch.nn.LSTM)]
        ours_lstm.load_state_dict({k.split(".", 1)[1]: v for k, v in sb3.items() if k.startswith(lstm + ".")})
        linears = [m for m in head.modules() if isinstance(m, torch.nn.Linear)]
        for layer, name in zip(linears, [f"mlp_extractor.{mlp}.0", f"mlp_extractor.{mlp}.2", out], strict=True):
            layer.load_state_dict({"weight": sb3[name + ".weight"], "bias": sb3[name + ".bias"]})


def test_sb3_choices_with_sb3s_weights_give_sb3s_logits_and_values():
    fx = torch.load(FIXTURE, weights_only=False)
    cfg = load_config(["agent=lstm_ppo", "env=Unlock", "env_options={obs_mode: symbolic}",
                       f"lstm_hidden={fx['lstm_hidden']}", *SB3_CHOICES])
    env = make_agent_env(cfg, 1, 0)
    net = get_agent("lstm_ppo").build(env, SimpleNamespace(**cfg))
    ours = {k for k, v in net.operator.state_dict().items() if v.dtype.is_floating_point and "encoder._" not in k}
    assert len(ours) == len(fx["state_dict"])  # parameter for parameter, nothing more
    _load_sb3_weights(net, fx["state_dict"])
    n_seq, t = fx["episode_start"].shape

    def state(key):
        """(n_seq, T, layers, hidden): SB3's starting state at each step, zero where an episode
        starts (as our collector stores it: the primer's reset state; SB3 multiplies the state by
        1 - episode_start instead, and TorchRL's recurrent mode reads the stored one)."""
        out = fx["states"][key][0][:, None, None].expand(n_seq, t, 1, -1).clone()
        out[fx["episode_start"]] = 0.0
        return out

    td = TensorDict({
        "observation": fx["observation"], "is_init": fx["episode_start"][..., None],
        "recurrent_state_h_actor": state("h_pi"), "recurrent_state_c_actor": state("c_pi"),
        "recurrent_state_h_critic": state("h_vf"), "recurrent_state_c_critic": state("c_vf"),
    }, batch_size=[n_seq, t])
    with torch.no_grad(), set_recurrent_mode(True):
        logits = net.actor(td.clone())["logits"]
        value = net.critic(td.clone())["state_value"]
    torch.testing.assert_close(logits.log_softmax(-1), fx["logits"], atol=1e-5, rtol=1e-5)  # SB3's: normalised
    torch.testing.assert_close(value, fx["value"], atol=1e-5, rtol=1e-5)
    dist = torch.distributions.Categorical(logits=logits)
    torch.testing.assert_close(dist.log_prob(fx["action"]), fx["log_prob"], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(dist.entropy(), fx["entropy"], atol=1e-5, rtol=1e-5)
    # the check can fail: from zero states (not the stored ones) the first steps differ
    td.apply_(lambda x: x.zero_() if x.dtype.is_floating_point else x)
    td["observation"] = fx["observation"]
    with torch.no_grad(), set_recurrent_mode(True):
        from_zero = net.actor(td.clone())["logits"]
    assert (from_zero.log_softmax(-1)[1, 0] - fx["logits"][1, 0]).abs().max() > 1e-4

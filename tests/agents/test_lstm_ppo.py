from __future__ import annotations

from types import SimpleNamespace

import pytest
import torch
from torchrl.collectors import Collector
from torchrl.modules import set_recurrent_mode

from elsllm_rl.agents import get_agent, make_agent_env
from elsllm_rl.run import load_config

SHARED = pytest.mark.parametrize("shared", [True, False], ids=["shared_lstm", "actor_and_critic_lstms"])


def _states(td) -> list[str]:
    return [k for k in td.keys() if isinstance(k, str) and k.startswith("recurrent_state")]


def _tiny(*options: str):
    """A 3-env RandomMaze batch env and a tiny LSTM-PPO for it."""
    cfg = load_config(["agent=lstm_ppo", "env=RandomMaze", "features=32", "lstm_hidden=16", *options])
    env = make_agent_env(cfg, 3, 0)
    return env, get_agent("lstm_ppo").build(env, SimpleNamespace(**cfg))


def _collect(env, policy, steps: int, batch: int = 1):
    """The ``batch``-th batch of ``steps`` steps per env the collector gives."""
    collector = Collector(env, policy, frames_per_batch=3 * steps, total_frames=3 * steps * batch)
    batches = iter(collector)
    for _ in range(batch):
        data = next(batches)
    collector.shutdown()
    return data


@SHARED
@pytest.mark.parametrize("skip", [True, False])
def test_recurrent_mode_replays_what_collection_computed(skip, shared):
    """Logits and values recomputed over whole sequences (is_init resets inside) equal the
    step-by-step ones the collector computed, for one LSTM or one each."""
    env, net = _tiny(f"lstm_skip={str(skip).lower()}", f"lstm_shared={str(shared).lower()}")
    first = next(m for m in net.operator.get_policy_head().modules() if isinstance(m, torch.nn.Linear))
    assert first.in_features == (32 + 16 if skip else 16)  # the actor's input width shows the skip
    lstms = [m for m in net.operator.modules() if isinstance(m, torch.nn.LSTM)]
    assert len(lstms) == (1 if shared else 2)
    data = _collect(env, net.policy, 40)
    assert data["is_init"][:, 1:].any(), "needs episode starts inside the sequences"
    assert len(_states(data)) == (2 if shared else 4)
    # where an episode starts the stored state is the reset one (TorchRL's recurrent mode reads
    # it as it is; SB3 zeroes its state there): tests/agents/test_lstm_ppo_sb3.py relies on it
    starts = data["is_init"].squeeze(-1)
    assert all((data[key][starts] == 0).all() for key in _states(data))
    replay = data.select("observation", "is_init", *_states(data)).clone()
    with torch.no_grad(), set_recurrent_mode(True):
        out = net.actor(replay.clone())
        values = net.critic(replay.clone())["state_value"]
    torch.testing.assert_close(out["logits"], data["logits"], atol=1e-5, rtol=1e-5)
    if not shared:  # the collector ran the critic's LSTM too, and recorded its values
        assert net.critic_in_collection
        torch.testing.assert_close(values, data["state_value"], atol=1e-5, rtol=1e-5)
        assert data["recurrent_state_h_critic"][:, 1:].abs().sum() > 0, "the critic's state was stepped"


@SHARED
def test_span_minibatches_replay_what_collection_computed(shared):
    """Minibatches cut as SB3-contrib cuts them (contiguous spans of the env-major batch, each
    holding the tail of one env's sequence and the head of the next): the recurrent pass over
    a span gives the collector's logits and values, because the span marks where each env's
    sequence begins and the LSTM starts each piece from the state stored there."""
    from elsllm_rl.training.ppo import span_minibatches

    torch.manual_seed(1)
    env, net = _tiny(f"lstm_shared={str(shared).lower()}")
    data = _collect(env, net.value_policy, 40, batch=2)  # its sequences start from carried-over states
    assert data["recurrent_state_h" + ("" if shared else "_actor")][:, 0].abs().sum() > 0
    data.set("step", torch.arange(data.numel()).view(*data.shape, 1))
    keys = ["observation", "is_init", "step", *_states(data)]
    out_key = "lstm_out" if shared else "lstm_out_actor"
    spans = [span for _ in range(3) for span in span_minibatches(data.select(*keys), 4)]  # three offsets
    flat = data.reshape(-1)
    crossing = 0
    for span in spans:
        index = span["step"].flatten()
        # where one env's sequence gives way to the next's, and no episode starts there anyway
        boundary = ((index % 40 == 0) & ~flat[index]["is_init"].squeeze(-1))[1:].any()
        crossing += int(boundary)
        with torch.no_grad(), set_recurrent_mode(True):
            logits = net.actor(span.clone())["logits"][0]
            values = net.critic(span.clone())["state_value"][0]
            unmarked = span.clone()
            unmarked.set("is_init", flat[index]["is_init"].unsqueeze(0))
            carried = net.actor(unmarked)[out_key][0]
        torch.testing.assert_close(logits, flat[index]["logits"], atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(values, flat[index]["state_value"], atol=1e-5, rtol=1e-5)
        if boundary:  # without the mark the LSTM would carry one env's state into the next
            assert (carried - flat[index][out_key]).abs().max() > 1e-4
    assert crossing >= 2, "the spans must cross from one env's sequence into the next"


@SHARED
def test_gae_bootstraps_from_the_values_the_collector_would_have_computed(shared):
    """GAE in recurrent mode: V(s_t) and V(s_{t+1}) over whole sequences, with episodes ending
    inside them, equal the critic's step-by-step values (the LSTM reset where an episode starts,
    not carried over from the episode before)."""
    from torchrl.objectives.value import GAE

    torch.manual_seed(0)
    env, net = _tiny(f"lstm_shared={str(shared).lower()}")
    data = _collect(env, net.value_policy, 60)
    done = data["next", "done"].squeeze(-1)
    assert done[:, :-1].sum() > 3, "needs episodes ending inside the sequences"
    step_values = data["state_value"].clone()
    data = data.exclude("state_value")
    advantage = GAE(gamma=0.99, lmbda=0.95, value_network=net.critic, average_gae=False, deactivate_vmap=True)
    with torch.no_grad(), set_recurrent_mode(True):
        advantage(data)
    torch.testing.assert_close(data["state_value"], step_values, atol=1e-5, rtol=1e-5)
    following = ~done[:, :-1]  # V(s_{t+1}) is the next step's V(s) wherever the episode goes on
    torch.testing.assert_close(data["next", "state_value"][:, :-1][following], step_values[:, 1:][following],
                               atol=1e-5, rtol=1e-5)


@SHARED
def test_gae_bootstraps_a_truncated_episode_from_its_final_observation_and_lstm_state(shared):
    """At a step-limit truncation GAE's V(s_{t+1}) is the critic's value of the episode's final
    observation, from the LSTM state the episode had reached (as SB3-contrib's RecurrentPPO
    bootstraps from ``terminal_observation`` and its LSTM state), not from a reset state."""
    from torchrl.objectives.value import GAE

    torch.manual_seed(0)
    env, net = _tiny("env_options={max_steps: 7, illegal_move: stay}", f"lstm_shared={str(shared).lower()}")
    data = _collect(env, net.value_policy, 40)
    truncated = data["next", "truncated"].squeeze(-1) & ~data["next", "terminated"].squeeze(-1)
    assert truncated.sum() >= 5, "needs truncations inside the sequences"
    advantage = GAE(gamma=0.99, lmbda=0.95, value_network=net.critic, average_gae=False, deactivate_vmap=True)
    replay = data.exclude("state_value")
    with torch.no_grad(), set_recurrent_mode(True):
        advantage(replay)
    final = data["next"][truncated].select("observation", *_states(data["next"])).clone()
    final.set("is_init", torch.zeros(final.shape[0], 1, dtype=torch.bool))
    with torch.no_grad():
        expected = net.critic(final)["state_value"]
        reset = final.clone()
        for key in _states(reset):
            reset[key].zero_()
        from_reset = net.critic(reset)["state_value"]
    assert (from_reset - expected).abs().max() > 1e-4, "the check must tell the episode's state from a reset one"
    torch.testing.assert_close(replay["next", "state_value"][truncated], expected, atol=1e-5, rtol=1e-5)


def test_a_checkpoint_from_before_lstm_shared_loads_under_the_current_names():
    """Before ``lstm_shared`` (a287d06) the default trunk (encoder, LSTM, skip) nested the encoder
    and the LSTM one sequence deeper; such a checkpoint loads with its own weights, and a policy of
    another layout is an error that says so, not torch's list of keys."""
    _, net = _tiny()
    state = net.state_dict()
    flat = "module.0.module."
    old = {("module.0.module.0.module." + k[len(flat):] if k.startswith(flat) else k): v
           for k, v in state["policy"].items()}
    assert set(old) != set(state["policy"]) and any(k.startswith("module.0.module.0.module.1.lstm") for k in old)
    torch.manual_seed(123)
    _, fresh = _tiny()
    fresh.load_state_dict({**state, "policy": old})
    for (name, a), b in zip(net.operator.named_parameters(), fresh.operator.parameters(), strict=True):
        assert torch.equal(a, b), name
    _, two = _tiny("lstm_shared=false")
    with pytest.raises(ValueError, match="does not fit this network"):
        fresh.load_state_dict(two.state_dict())

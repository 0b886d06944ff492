from __future__ import annotations

from types import SimpleNamespace

import pytest
import torch
from torchrl.collectors import Collector
from torchrl.modules import set_recurrent_mode

from elsllm_rl.agents import get_agent, make_agent_env
from elsllm_rl.run import load_config


@pytest.mark.parametrize("skip", [True, False])
def test_recurrent_mode_replays_what_collection_computed(skip):
    """Logits recomputed over whole sequences (is_init resets inside) equal the step-by-step ones."""
    cfg = load_config(
        ["agent=lstm_ppo", "env=RandomMaze", "features=32", "lstm_hidden=16", f"lstm_skip={str(skip).lower()}"]
    )
    env = make_agent_env(cfg, 3, 0)
    net = get_agent("lstm_ppo").build(env, SimpleNamespace(**cfg))
    first = next(m for m in net.operator.get_policy_head().modules() if isinstance(m, torch.nn.Linear))
    assert first.in_features == (32 + 16 if skip else 16)  # the actor's input width shows the skip
    collector = Collector(env, net.actor, frames_per_batch=3 * 40, total_frames=3 * 40)
    data = next(iter(collector))
    collector.shutdown()
    assert data["is_init"][:, 1:].any(), "needs episode starts inside the sequences"
    replay = data.select(
        *[k for k in data.keys() if k in ("observation", "is_init", "recurrent_state_h", "recurrent_state_c")]
    ).clone()
    replay.set("recurrent_state_h", data["recurrent_state_h"].clone())
    with torch.no_grad(), set_recurrent_mode(True):
        out = net.actor(replay)
    torch.testing.assert_close(out["logits"], data["logits"], atol=1e-5, rtol=1e-5)

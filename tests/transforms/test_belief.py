from __future__ import annotations

import functools

import pytest
import torch
from tensordict import TensorDict
from torchrl.collectors import MultiSyncCollector
from torchrl.envs import ParallelEnv, SerialEnv
from torchrl.envs.utils import check_env_specs

from elsllm_rl import BeliefTransform, make_env

WINDOW, KEEP, BETA = 8, 3, 2.0
MAZE = dict(illegal_move="stay", max_steps=13)  # episodes of 13 steps: resets and re-encodes


def _belief_env(num_envs=1, **kw):
    env = make_env("RandomMaze", num_envs=num_envs, seed=kw.pop("seed", 0), **MAZE)
    env.append_transform(BeliefTransform(lm="tiny", beta=BETA, window=WINDOW, keep=KEEP, **kw))
    return env


def _reference(token_dim, **kw):
    return BeliefTransform(lm="tiny", beta=BETA, window=WINDOW, keep=KEEP, token_dim=token_dim, **kw)


def _aligned(ref: BeliefTransform, tokens: torch.Tensor) -> torch.Tensor:
    td = TensorDict({"token": tokens}, batch_size=tokens.shape[:1])
    for module in list(ref.kebse)[:-1]:  # JLP and Hopfield retrieval, not the LM step
        td = module(td)
    return td["lm_input"]


def _check_beliefs_match_recompute(tokens, beliefs, starts, ref):
    """tokens, beliefs: (B, T, .); starts: (B, T) episode starts. Full recompute per step."""
    b, t, _ = tokens.shape
    for i in range(b):
        e = _aligned(ref, tokens[i])
        context: list[torch.Tensor] = []
        for step in range(t):
            if starts[i, step]:
                context = []
            if len(context) >= WINDOW:
                context = context[-KEEP:]
            context.append(e[step])
            expected = ref.lm.sequence(torch.stack(context)[None])[0, -1]
            torch.testing.assert_close(beliefs[i, step], expected, atol=1e-4, rtol=0)


def _starts_from_done(data):
    done = data["next", "done"].squeeze(-1)
    starts = torch.zeros_like(done)
    starts[:, 0] = True
    starts[:, 1:] = done[:, :-1]
    return starts


def test_public_contract_and_specs():
    env = make_env("DoorKey-5x5", num_envs=2, obs_mode="symbolic")
    env.append_transform(
        BeliefTransform(lm="tiny", beta=1.0, window=16, in_keys=["token"], out_keys=["belief"])
    )
    check_env_specs(env)
    td = env.rollout(5)
    assert td["next", "belief"].dtype == torch.float32 and td["next", "belief"].shape == (2, 5, 32)
    unbatched = _belief_env()
    check_env_specs(unbatched)


@pytest.mark.parametrize("fold", [True, False])
def test_batched_rollout_matches_full_recompute(fold):
    env = _belief_env(num_envs=3, fold=fold)
    data = env.rollout(40, break_when_any_done=False)
    assert data["next", "done"].any()
    ref = _reference(data["token"].shape[-1], fold=fold)
    _check_beliefs_match_recompute(data["token"], data["belief"], _starts_from_done(data), ref)
    # the next belief is the belief of the following step within an episode
    same = ~data["next", "done"].squeeze(-1)[:, :-1]
    torch.testing.assert_close(data["next", "belief"][:, :-1][same], data["belief"][:, 1:][same])


def _step(env, td, actions):
    td = td.clone()
    td["action"] = torch.as_tensor(actions)
    return env.step(td)["next"]


@pytest.mark.parametrize("kind", ["serial", pytest.param("parallel", marks=pytest.mark.slow)])
def test_partial_reset_clears_only_reset_envs(kind):
    single = functools.partial(make_env, "DoorKey-5x5", obs_mode="symbolic")
    batched = SerialEnv(3, single) if kind == "serial" else ParallelEnv(3, single, mp_start_method="fork")
    from torchrl.envs import TransformedEnv

    env = TransformedEnv(batched, BeliefTransform(lm="tiny", beta=BETA, window=WINDOW, keep=KEEP))
    try:
        td = env.reset()
        tokens = [td["token"]]
        for a in ([0, 1, 0], [1, 1, 0], [0, 0, 1]):  # turning never ends a MiniGrid episode
            td = _step(env, td, a)
            tokens.append(td["token"])
        before = td["belief"].clone()
        td["_reset"] = torch.tensor([[False], [True], [False]])
        out = env.reset(td)
        torch.testing.assert_close(out["belief"][[0, 2]], before[[0, 2]])
        nxt = _step(env, out, [1, 1, 1])
        tokens.append(nxt["token"])
        ref = _reference(tokens[0].shape[-1])
        seq = torch.stack(tokens, 1)  # (3, 5, d)
        # env 0 (and 2) ran on: its belief is the LM over its 5 tokens
        e0 = _aligned(ref, seq[0])
        torch.testing.assert_close(nxt["belief"][0], ref.lm.sequence(e0[None])[0, -1], atol=1e-4, rtol=0)
        # env 1 started again: [reset token], then [reset token, next token]
        e1 = _aligned(ref, torch.stack([out["token"][1], nxt["token"][1]]))
        torch.testing.assert_close(out["belief"][1], ref.lm.sequence(e1[None, :1])[0, -1], atol=1e-4, rtol=0)
        torch.testing.assert_close(nxt["belief"][1], ref.lm.sequence(e1[None])[0, -1], atol=1e-4, rtol=0)
    finally:
        env.close()


def _single_belief_env():
    return _belief_env(num_envs=1)


@pytest.mark.slow
def test_parallel_env_with_belief_in_workers_matches_recompute():
    env = ParallelEnv(2, _single_belief_env, mp_start_method="fork")
    try:
        data = env.rollout(30, break_when_any_done=False)
    finally:
        env.close()
    ref = _reference(data["token"].shape[-1])
    _check_beliefs_match_recompute(data["token"], data["belief"], _starts_from_done(data), ref)


@pytest.mark.slow
def test_multisync_collector_matches_recompute():
    make = functools.partial(_belief_env, num_envs=2)
    collector = MultiSyncCollector([make, make], None, frames_per_batch=48, total_frames=96, cat_results="stack")
    batches = []
    try:
        for data in collector:
            batches.append(data.reshape(-1, data.shape[-1]))
    finally:
        collector.shutdown()
    data = torch.cat(batches, 1)
    assert data["next", "done"].any()
    ref = _reference(data["token"].shape[-1])
    _check_beliefs_match_recompute(data["token"], data["belief"], _starts_from_done(data), ref)


def test_env_train_keeps_the_lm_frozen():
    env = _belief_env(num_envs=2)
    transform = env.transform[-1]
    before = {k: v.clone() for k, v in transform.lm.hf_model.state_dict().items()}
    env.train()
    env.rollout(30, break_when_any_done=False)
    p_before = transform.projection.weight.clone()
    env.train()
    env.rollout(10, break_when_any_done=False)
    assert not transform.lm.hf_model.training
    after = transform.lm.hf_model.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)
    p_after = transform.projection.weight
    assert torch.equal(p_before, p_after)
    assert not any(p.requires_grad for p in transform.parameters())


def test_bad_arguments():
    with pytest.raises(ValueError, match="beta"):
        BeliefTransform(lm="tiny", beta=-1.0, window=8)
    with pytest.raises(TypeError, match="unknown option"):
        BeliefTransform(lm="tiny", window=8, temperature=3)
    with pytest.raises(FileNotFoundError, match="/no/such/model"):
        BeliefTransform(lm="/no/such/model")
    t = BeliefTransform(lm="tiny", window=8, token_dim=10)
    with pytest.raises(ValueError, match="size 10"):
        t._build(11)


@pytest.mark.parametrize("lm", ["tiny", "tiny-gpt2"])
def test_every_built_in_lm_works_with_the_default_window(lm):
    env = make_env("DoorKey-5x5", num_envs=2, obs_mode="symbolic")
    env.append_transform(BeliefTransform(lm=lm))
    assert env.transform[-1].lm.window == 128
    assert torch.isfinite(env.rollout(3)["next", "belief"]).all()


def test_default_window_is_clamped_to_a_short_lm_and_an_explicit_one_is_refused(tmp_path, caplog):
    from transformers import BertConfig, BertModel

    config = BertConfig(vocab_size=64, hidden_size=16, num_hidden_layers=1, num_attention_heads=2,
                        intermediate_size=32, max_position_embeddings=40)
    BertModel(config).save_pretrained(tmp_path / "short")
    with caplog.at_level("INFO", logger="elsllm_rl.modules.lm.families"):
        transform = BeliefTransform(lm=str(tmp_path / "short"))
    assert transform.lm.window == 40
    assert sum("the default 128 exceeds" in r.getMessage() for r in caplog.records) == 1
    with pytest.raises(ValueError, match="window=128 exceeds the model's 40 positions"):
        BeliefTransform(lm=str(tmp_path / "short"), window=128)


def test_importing_the_package_prints_nothing():
    import subprocess
    import sys

    # torchrl first too: it imports procgen, and procgen the legacy gym (scripts/setup.sh
    # removes gym's notice printer; elsllm_rl swallows the notice where it is installed)
    for code in ("import elsllm_rl, elsllm_rl.training", "import torchrl.envs, elsllm_rl"):
        res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
        assert res.returncode == 0 and res.stdout == "" and res.stderr == "", res.stderr


def test_episode_start_cache_hits_and_beliefs_still_match_the_recompute():
    env = make_env("DoorKey-5x5", num_envs=3, seed=0, obs_mode="symbolic", max_steps=6)
    belief = BeliefTransform(lm="tiny", beta=BETA, window=WINDOW, keep=KEEP)
    env.append_transform(belief)
    data = env.rollout(60, break_when_any_done=False)  # ten episodes per env, few distinct first views
    assert belief.lm.kernel.start_cache.hits > 0
    ref = _reference(data["token"].shape[-1])
    _check_beliefs_match_recompute(data["token"], data["belief"], _starts_from_done(data), ref)

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
import torch
from tensordict import TensorDict

from elsllm_rl.modules import FrozenLanguageModel, load_hf_model
from tests.conftest import needs_minilm


def _context_reference(lm: FrozenLanguageModel, embeds, resets, window, keep):
    """Belief of every step by a full causal recompute over the tracked context."""
    b, t, _ = embeds.shape
    contexts = [[] for _ in range(b)]
    out = torch.zeros(b, t, lm.width)
    for step in range(t):
        for i in range(b):
            if resets[i, step]:
                contexts[i] = []
            if len(contexts[i]) >= window:
                contexts[i] = contexts[i][-keep:]
            contexts[i].append(embeds[i, step])
            out[i, step] = lm.sequence(torch.stack(contexts[i])[None])[0, -1]
    return out


def _incremental(lm: FrozenLanguageModel, embeds, resets):
    b, t, _ = embeds.shape
    lm.allocate(b)
    out = []
    for step in range(t):
        td = TensorDict({"lm_input": embeds[:, step], "is_init": resets[:, step]}, batch_size=[b])
        out.append(lm(td)["belief"])
    return torch.stack(out, 1)


def _check_incremental_equals_recompute(lm, window, keep, steps=45, batch=3):
    embeds = torch.randn(batch, steps, lm.width) * 0.5
    resets = torch.zeros(batch, steps, dtype=torch.bool)
    resets[:, 0] = True
    resets[0, 17] = True  # env 0 restarts; the others run on through re-encodes
    resets[batch - 1, 30 % steps] = True
    inc = _incremental(lm, embeds, resets)
    ref = _context_reference(lm, embeds, resets, window, keep)
    torch.testing.assert_close(inc, ref, atol=1e-4, rtol=0)


@pytest.mark.parametrize("name", ["tiny", "tiny-gpt2"])
def test_incremental_equals_recompute_across_reencodes_and_resets(name):
    lm = FrozenLanguageModel(name, window=12, keep=5)
    _check_incremental_equals_recompute(lm, 12, 5)


def test_subset_rows_and_default_keep():
    lm = FrozenLanguageModel("tiny", window=8)
    assert lm.kernel.keep == 2
    lm.allocate(4)
    e = torch.randn(4, lm.width)
    lm(TensorDict({"lm_input": e}, batch_size=[4]))
    # Advance only envs 1 and 3: the others' lengths stay.
    td = TensorDict({"lm_input": e[:2], "env_index": torch.tensor([1, 3])}, batch_size=[2])
    lm(td)
    assert lm.kernel.length.tolist() == [1, 2, 1, 2]


def test_intermediate_layer_is_that_hidden_state():
    lm = FrozenLanguageModel("tiny", window=16, layer=1)
    e = torch.randn(2, 6, lm.width)
    inc = _incremental(lm, e, torch.zeros(2, 6, dtype=torch.bool))
    ref = load_hf_model("tiny")(inputs_embeds=e, output_hidden_states=True).hidden_states[1]
    torch.testing.assert_close(inc, ref, atol=1e-5, rtol=0)


def test_gpt2_directory_loads_through_the_same_path(tmp_path):
    from transformers import GPT2Config, GPT2Model

    torch.manual_seed(1)
    GPT2Model(GPT2Config(n_layer=2, n_embd=32, n_head=4, vocab_size=300, n_positions=64)).save_pretrained(tmp_path)
    lm = FrozenLanguageModel(str(tmp_path), window=10, keep=4)
    assert lm.input_embeddings.shape == (300, 32)
    _check_incremental_equals_recompute(lm, 10, 4, steps=30)


def test_frozen_is_frozen():
    lm = FrozenLanguageModel("tiny", window=8)
    before = {k: v.clone() for k, v in lm.hf_model.state_dict().items()}
    lm.train()
    assert not lm.hf_model.training
    assert all(not p.requires_grad for p in lm.hf_model.parameters())
    _incremental(lm, torch.randn(2, 20, lm.width), torch.zeros(2, 20, dtype=torch.bool))
    after = lm.hf_model.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)


def test_bad_models(tmp_path):
    with pytest.raises(FileNotFoundError, match="no-such-dir"):
        FrozenLanguageModel(str(tmp_path / "no-such-dir"))
    with pytest.raises(FileNotFoundError, match="config.json"):
        FrozenLanguageModel(str(tmp_path))
    (tmp_path / "t5").mkdir()
    (tmp_path / "t5" / "config.json").write_text(json.dumps({"model_type": "t5"}))
    with pytest.raises(ValueError, match="'t5'.*supported model types"):
        FrozenLanguageModel(str(tmp_path / "t5"))
    with pytest.raises(ValueError, match="window"):
        FrozenLanguageModel("tiny", window=1000)
    with pytest.raises(ValueError, match="keep"):
        FrozenLanguageModel("tiny", window=8, keep=8)
    with pytest.raises(ValueError, match="layer"):
        FrozenLanguageModel("tiny", window=8, layer=7)
    lm = FrozenLanguageModel("tiny", window=8)
    with pytest.raises(ValueError, match="width 32"):
        lm(TensorDict({"lm_input": torch.randn(2, 31)}, batch_size=[2]))


@needs_minilm
@pytest.mark.minilm
def test_minilm_loads_offline_and_gives_finite_beliefs():
    code = (
        "import torch\n"
        "from elsllm_rl.modules import FrozenLanguageModel\n"
        "lm = FrozenLanguageModel('minilm', window=16)\n"
        "assert lm.width == 384 and lm.input_embeddings.shape == (30522, 384)\n"
        "from tensordict import TensorDict\n"
        "out = lm(TensorDict({'lm_input': lm.input_embeddings[:4].clone()}, batch_size=[4]))['belief']\n"
        "assert torch.isfinite(out).all() and out.std() > 0\n"
        "print('ok')\n"
    )
    env = dict(os.environ, HF_HUB_OFFLINE="1", TRANSFORMERS_OFFLINE="1")
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0 and "ok" in res.stdout, res.stderr[-2000:]


@needs_minilm
@pytest.mark.minilm
def test_minilm_incremental_equals_recompute():
    lm = FrozenLanguageModel("minilm", window=10, keep=4)
    _check_incremental_equals_recompute(lm, 10, 4, steps=24, batch=2)


def _general_pass_step(kernel, e):
    """The step as the general causal pass computes it for one token (the kernel before
    the one-token decode path): the reference the decode step must equal."""
    env_rows = torch.arange(kernel.batch_size)
    length = kernel.admit(e, None, env_rows)
    h = kernel.encode(e[:, None], length, None)[:, 0]
    kernel.cache.advance(env_rows)
    return h


@pytest.mark.parametrize("lm_name", ["tiny", "tiny-gpt2"])
def test_decode_step_equals_the_general_causal_pass(lm_name):
    from elsllm_rl.modules import FrozenLanguageModel

    a = FrozenLanguageModel(lm_name, window=8, keep=3)
    b = FrozenLanguageModel(lm_name, window=8, keep=3)
    torch.manual_seed(0)
    for lm in (a, b):
        lm.allocate(3)
    for t in range(20):
        e = torch.randn(3, a.width)
        mask = torch.tensor([t % 7 == 0, t % 5 == 0, False])
        a.reset(mask)
        b.reset(mask)
        torch.testing.assert_close(a.kernel.step(e), _general_pass_step(b.kernel, e), atol=1e-5, rtol=0)


def test_start_cache_skips_the_lm_and_changes_nothing():
    import torch

    from elsllm_rl.modules import FrozenLanguageModel

    cached = FrozenLanguageModel("tiny", window=8, keep=3, start_cache=4)
    plain = FrozenLanguageModel("tiny", window=8, keep=3)
    firsts = torch.randn(2, cached.width)
    for lm in (cached, plain):
        lm.allocate(2)
    outs = {id(cached): [], id(plain): []}
    for episode in range(3):
        for lm in (cached, plain):
            lm.reset(torch.ones(2, dtype=torch.bool))
            outs[id(lm)].append(lm.kernel.step(firsts))  # the same first tokens every episode
            for t in range(10):
                outs[id(lm)].append(lm.kernel.step(torch.full((2, lm.width), 0.01 * (t + episode))))
    assert cached.kernel.start_cache.hits == 4  # episodes 2 and 3, two envs each
    for x, y in zip(outs[id(cached)], outs[id(plain)], strict=True):
        torch.testing.assert_close(x, y, atol=1e-6, rtol=0)
    cached.refresh()
    assert len(cached.kernel.start_cache) == 0  # new weights: the remembered passes are gone


@pytest.mark.parametrize(("dtype", "min_cos"), [("bfloat16", 0.999), ("int8", 0.98)])
def test_reduced_precision_beliefs_stay_close_to_float32(dtype, min_cos):
    import torch

    from elsllm_rl.modules import FrozenLanguageModel

    ref = FrozenLanguageModel("tiny", window=16)
    low = FrozenLanguageModel("tiny", window=16, lm_dtype=dtype)
    for lm in (ref, low):
        lm.allocate(4)
    torch.manual_seed(0)
    embeddings = ref.input_embeddings[torch.randint(0, 512, (30, 4))]  # real rows of the vocabulary
    a = torch.stack([ref.kernel.step(e) for e in embeddings])
    b = torch.stack([low.kernel.step(e) for e in embeddings])
    assert not torch.equal(a, b)
    cos = torch.nn.functional.cosine_similarity(a, b, dim=-1)
    assert cos.min() > min_cos, float(cos.min())


def test_unknown_lm_dtype_is_refused():
    from elsllm_rl.modules import FrozenLanguageModel

    with pytest.raises(ValueError, match="lm_dtype must be one of"):
        FrozenLanguageModel("tiny", window=16, lm_dtype="float16")

"""The TransformerXL port against Hugging Face's (transformers 4.35) recorded outputs.

The fixtures (tests/fixtures/transfo_xl, made by its make_fixture.py) are two small random
checkpoints in the original key layout and, for fixed inputs, Hugging Face's hidden states
of every layer run as 3 segments with memory and token by token with memory.
"""
from __future__ import annotations

import json
import pathlib
import shutil

import pytest
import torch
from tensordict import TensorDict

from elsllm_rl.modules import FrozenLanguageModel, load_hf_model
from elsllm_rl.modules.lm.transfo_xl import (
    TransfoXLConfig,
    TransfoXLModel,
    load_transfo_xl,
)
from elsllm_rl.modules.lm.transfo_xl_kernel import (
    IncrementalTransfoXL,
    TransfoXLWeights,
)
from tests.scripts import run_script

FIXTURES = pathlib.Path(__file__).resolve().parents[1] / "fixtures" / "transfo_xl"
NAMES = ["post_ln", "pre_ln"]  # wt103-like (two clusters, untied biases, same_length); pre-LN, tied, clamped
TOL = {"atol": 1e-5, "rtol": 0}


def _reference(name):
    return torch.load(FIXTURES / name / "reference.pt", weights_only=True)


def _run(model, embeds, chunk):
    mems, outs = None, []
    for start in range(0, embeds.shape[1], chunk):
        out = model(embeds[:, start:start + chunk], mems, output_hidden_states=True)
        mems = out.mems
        outs.append(torch.stack(out.hidden_states))
    return torch.cat(outs, 2)


@pytest.mark.parametrize("name", NAMES)
def test_one_pass_with_memory_matches_hugging_face(name):
    model, ref = load_transfo_xl(FIXTURES / name), _reference(name)
    torch.testing.assert_close(_run(model, ref["inputs_embeds"], int(ref["segment_len"])), ref["segments"], **TOL)
    torch.testing.assert_close(_run(model, ref["inputs_embeds"], 1), ref["tokens"], **TOL)
    torch.testing.assert_close(model.vocabulary_embeddings(), ref["vocabulary"], **TOL)


@pytest.mark.parametrize("name", NAMES)
def test_band_pass_is_token_by_token(name):
    model, ref = load_transfo_xl(FIXTURES / name), _reference(name)
    band = torch.stack(model(ref["inputs_embeds"], output_hidden_states=True, band=True).hidden_states)
    torch.testing.assert_close(band, ref["tokens"], **TOL)
    if not model.config.same_length:  # without same_length a segment sees more than its band
        assert (ref["segments"] - ref["tokens"]).abs().max() > 1e-2


@pytest.mark.parametrize("name", NAMES)
def test_incremental_kernel_matches_hugging_face_token_by_token(name):
    model, ref = load_transfo_xl(FIXTURES / name), _reference(name)
    embeds = ref["inputs_embeds"]
    for layer in range(1, model.config.n_layer + 1):
        kernel = IncrementalTransfoXL(TransfoXLWeights.from_model(model), window=model.config.mem_len, layer=layer)
        kernel.allocate(embeds.shape[0])
        steps = torch.stack([kernel.step(embeds[:, t]) for t in range(embeds.shape[1])], 1)
        torch.testing.assert_close(steps, ref["tokens"][layer], **TOL)


def _incremental(lm, embeds, resets):
    lm.allocate(embeds.shape[0])
    out = []
    for t in range(embeds.shape[1]):
        td = TensorDict({"lm_input": embeds[:, t], "is_init": resets[:, t]}, batch_size=[embeds.shape[0]])
        out.append(lm(td)["belief"])
    return torch.stack(out, 1)


@pytest.mark.parametrize("name", NAMES)
def test_reset_clears_only_that_envs_memory(name):
    lm = FrozenLanguageModel(FIXTURES / name, window=4)
    embeds = torch.randn(3, 20, lm.width)
    resets = torch.zeros(3, 20, dtype=torch.bool)
    resets[:, 0] = True
    resets[1, 9] = True
    inc = _incremental(lm, embeds, resets)
    # env 0 and 2 ran on: one band pass over their 20 tokens; env 1 restarted at step 9
    torch.testing.assert_close(inc[[0, 2]], lm.sequence(embeds[[0, 2]]), **TOL)
    torch.testing.assert_close(inc[1, :9], lm.sequence(embeds[1:2, :9])[0], **TOL)
    torch.testing.assert_close(inc[1, 9:], lm.sequence(embeds[1:2, 9:])[0], **TOL)


def test_rows_subsets_start_cache_and_layers():
    lm = FrozenLanguageModel(FIXTURES / "post_ln", window=3, layer=2)
    cached = FrozenLanguageModel(FIXTURES / "post_ln", window=3, layer=2, start_cache=8)
    first = torch.randn(1, lm.width).expand(4, -1)  # every episode starts with the same token
    embeds = torch.cat([first[:, None], torch.randn(4, 9, lm.width)], 1)
    embeds[:, 6] = first
    resets = torch.zeros(4, 10, dtype=torch.bool)
    resets[:, [0, 6]] = True  # the second episodes start from a remembered pass
    torch.testing.assert_close(_incremental(cached, embeds, resets), _incremental(lm, embeds, resets), **TOL)
    assert cached.kernel.start_cache.hits == 4
    # stepping envs 1 and 3 only, by env_index, leaves the others' memory alone
    lm.allocate(4)
    for t in range(5):
        lm(TensorDict({"lm_input": embeds[[1, 3], t], "env_index": torch.tensor([1, 3])}, batch_size=[2]))
    out = lm(TensorDict({"lm_input": embeds[:, 0]}, batch_size=[4]))["belief"]
    torch.testing.assert_close(out[[0, 2]], lm.sequence(embeds[[0, 2], :1])[:, 0], **TOL)
    torch.testing.assert_close(
        out[[1, 3]], lm.sequence(torch.cat([embeds[[1, 3], :5], embeds[[1, 3], :1]], 1))[:, -1], **TOL
    )


def test_hopfield_patterns_are_the_adaptive_embeddings():
    lm = FrozenLanguageModel(FIXTURES / "post_ln")
    ref = _reference("post_ln")
    torch.testing.assert_close(lm.input_embeddings, ref["vocabulary"], **TOL)
    assert lm.input_embeddings.shape == (60, 16)
    assert lm.window == 6  # the config's mem_len, below the default 128


def test_bf16_step_stays_close():
    lm = FrozenLanguageModel(FIXTURES / "post_ln", window=4)
    bf16 = FrozenLanguageModel(FIXTURES / "post_ln", window=4, lm_dtype="bfloat16")
    embeds = torch.randn(2, 8, lm.width)
    resets = torch.zeros(2, 8, dtype=torch.bool)
    a, b = _incremental(lm, embeds, resets), _incremental(bf16, embeds, resets)
    assert torch.nn.functional.cosine_similarity(a, b, dim=-1).min() > 0.99


def test_wt103_default_config_and_flops():
    cfg = TransfoXLConfig()
    assert (cfg.n_layer, cfg.d_model, cfg.vocab_size, cfg.cutoffs, cfg.div_val) == (
        18,
        1024,
        267735,
        [20000, 40000, 200000],
        4,
    )
    small = TransfoXLConfig(
        vocab_size=30,
        cutoffs=[10],
        div_val=2,
        d_model=8,
        d_embed=8,
        n_head=2,
        d_head=4,
        d_inner=16,
        n_layer=2,
        mem_len=4,
    )
    weights = TransfoXLWeights.from_model(TransfoXLModel(small))
    assert IncrementalTransfoXL.flops_per_token(weights, 4) > IncrementalTransfoXL.flops_per_token(weights, 0)


def _copy(name, tmp_path):
    out = tmp_path / name
    shutil.copytree(FIXTURES / name, out)
    return out


def test_bad_checkpoints_are_named(tmp_path):
    d = _copy("post_ln", tmp_path)
    (d / "pytorch_model.bin").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="cannot read TransfoXL weights .*pytorch_model.bin"):
        load_transfo_xl(d)
    (d / "pytorch_model.bin").unlink()
    with pytest.raises(FileNotFoundError, match="has no weights: expected one of model.safetensors, pytorch_model.bin"):
        load_transfo_xl(d)
    d = _copy("pre_ln", tmp_path)
    config = json.loads((d / "config.json").read_text())
    (d / "config.json").write_text(json.dumps({**config, "d_inner": 64}))
    with pytest.raises(ValueError, match="do not fit its config.json .*mis-shaped: layers.0.pos_ff"):
        load_transfo_xl(d)
    (d / "config.json").write_text(json.dumps({**config, "n_layer": 3}))
    with pytest.raises(ValueError, match="missing: layers.2"):
        load_transfo_xl(d)
    (d / "config.json").write_text(json.dumps({**config, "attn_type": 1}))
    with pytest.raises(ValueError, match="attn_type=1"):
        load_transfo_xl(d)
    with pytest.raises(ValueError, match="model_type is 'gpt2'"):
        TransfoXLConfig.from_dict({"model_type": "gpt2"})


def test_frozen_lm_options_that_do_not_apply_are_refused():
    with pytest.raises(ValueError, match="no window re-encode"):
        FrozenLanguageModel(FIXTURES / "post_ln", window=4, keep=2)
    with pytest.raises(ValueError, match="mem_len\\) must be >= 1"):
        FrozenLanguageModel(FIXTURES / "post_ln", window=0)


def test_loads_through_load_hf_model_frozen():
    model = load_hf_model(str(FIXTURES / "pre_ln"))
    assert isinstance(model, TransfoXLModel)
    assert not any(p.requires_grad for p in model.parameters())
    assert model.config.num_hidden_layers == 2


def test_ablations_refuse_a_transfo_xl(tmp_path):
    from types import SimpleNamespace

    from elsllm_rl.agents.ablations import build_train_input, build_train_llm

    cfg = SimpleNamespace(lm=str(FIXTURES / "post_ln"), window=4, kebse_seed=0)
    for build in (build_train_input, build_train_llm):
        with pytest.raises(ValueError, match="do not support a TransfoXL LM"):
            build(None, cfg)


def test_move_reaches_the_memory_and_every_kernel_tensor():
    meta = torch.device("meta")
    lm = FrozenLanguageModel(FIXTURES / "post_ln", window=4)
    lm.allocate(3)
    lm.to(meta)
    tensors = lm.kernel.tensors()
    assert {"cache.length", "cache.keys0", "weights.inv_freq", "position_keys0", "decode0.0.weight_t"} <= set(tensors)
    assert [name for name, t in tensors.items() if t.device != meta] == []
    assert lm.kernel.cache.keys[0].shape[0] == 3
    assert next(load_hf_model(str(FIXTURES / "post_ln")).parameters()).device == torch.device("cpu")


@pytest.mark.parametrize("agent", ["elsllm", "helm"])
def test_recipe_trains_with_a_transfo_xl_directory(tmp_path, agent):
    import importlib.util

    root = pathlib.Path(__file__).resolve().parents[2]
    spec = importlib.util.spec_from_file_location("train_recipe", root / "recipes" / "train.py")
    train = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(train)
    run_dir = tmp_path / agent
    code = train.main(
        [
            f"agent={agent}",
            f"lm={FIXTURES / 'post_ln'}",
            "window=4",
            "env=DoorKey-5x5",
            "env_options={obs_mode: symbolic}",
            "num_envs=2",
            "rollout_len=16",
            "minibatches=2",
            "epochs=1",
            "features=16",
            "total_frames=64",
            "progress=false",
            f"run_dir={run_dir}",
        ]
    )
    assert code == 0
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["frames"] == 64


def test_wt103_bench_script_runs_on_the_small_shape():
    """bench/transfo_xl_wt103.py (its wt103 table is in docs/benchmarks.md) at a small shape writes nothing."""
    root = pathlib.Path(__file__).resolve().parents[2]
    doc = (root / "docs" / "benchmarks.md").read_text()
    res = run_script("bench/transfo_xl_wt103.py", "--shape", "small", "--envs", "2")
    assert res.returncode == 0, res.stderr[-2000:]
    assert "belief env-steps/s, mem_len 8" in res.stdout
    assert (root / "docs" / "benchmarks.md").read_text() == doc

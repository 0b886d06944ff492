"""TransformerXL (Dai et al. 2019), the paper's and HELM's frozen LM, in the checkpoint layout
of Hugging Face's ``TransfoXLModel`` (which transformers 5 no longer ships).

Relative positional attention with the ``r_w_bias``/``r_r_bias`` terms, segment memory of
``mem_len`` hidden states per layer, the adaptive input embedding (``div_val``,
``cutoffs``, a projection per cluster) and pre- or post-LN layers. A full pass with
memory computes what ``transformers==4.35``'s ``TransfoXLModel`` computes (checked against
its recorded outputs in ``tests/fixtures/transfo_xl``); the incremental, one token per env
kernel is :class:`~elsllm_rl.modules.lm.transfo_xl_kernel.IncrementalTransfoXL`.
"""
from __future__ import annotations

import json
import logging
import math
import pathlib
from dataclasses import dataclass, field, fields

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["TransfoXLConfig", "TransfoXLModel", "TransfoXLOutput", "is_transfo_xl_dir", "load_transfo_xl"]

logger = logging.getLogger(__name__)

#: weight files of a Hugging Face directory, in the order they are looked for
WEIGHT_FILES = ("model.safetensors", "pytorch_model.bin")


@dataclass
class TransfoXLConfig:
    """The fields of a Hugging Face ``transfo-xl`` ``config.json`` that the model uses.

    Defaults are ``transfo-xl-wt103``'s (18 layers, 1024 wide, 16 heads of 64, a 267,735
    word vocabulary in four clusters).
    """

    vocab_size: int = 267735
    cutoffs: list[int] = field(default_factory=lambda: [20000, 40000, 200000])
    d_model: int = 1024
    d_embed: int = 1024
    n_head: int = 16
    d_head: int = 64
    d_inner: int = 4096
    div_val: int = 4
    pre_lnorm: bool = False
    n_layer: int = 18
    mem_len: int = 1600
    clamp_len: int = 1000
    same_length: bool = True
    untie_r: bool = True
    layer_norm_epsilon: float = 1e-5
    attn_type: int = 0
    model_type: str = "transfo-xl"

    @property
    def num_hidden_layers(self) -> int:
        return self.n_layer

    @property
    def hidden_size(self) -> int:
        return self.d_model

    @classmethod
    def from_dict(cls, config: dict) -> TransfoXLConfig:
        """From a ``config.json`` dict; unknown keys (dropout, init, the softmax's) are ignored.

        Raises:
            ValueError: not a ``transfo-xl`` config, an attention type other than the
                relative one of the checkpoints (``attn_type`` 0), or inconsistent sizes.
        """
        if config.get("model_type") != "transfo-xl":
            raise ValueError(
                f"not a TransfoXL config: model_type is {config.get('model_type')!r}, expected 'transfo-xl'"
            )
        if "vocab_size" not in config and "n_token" in config:  # the oldest configs
            config = {**config, "vocab_size": config["n_token"]}
        names = {f.name for f in fields(cls)}
        out = cls(**{k: v for k, v in config.items() if k in names})
        if out.attn_type != 0:
            raise ValueError(
                f"TransfoXL attn_type={out.attn_type}: only the relative attention of the "
                "released checkpoints (attn_type 0) is implemented, as in Hugging Face's"
            )
        if list(out.cutoffs) != sorted(out.cutoffs) or any(not 0 < c < out.vocab_size for c in out.cutoffs):
            raise ValueError(f"TransfoXL cutoffs {out.cutoffs} must increase within 1..vocab_size-1 ({out.vocab_size})")
        if out.mem_len < 1:
            raise ValueError(f"TransfoXL mem_len must be >= 1, got {out.mem_len}")
        return out

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


class AdaptiveEmbedding(nn.Module):
    """Adaptive input embedding: cluster ``i`` (ids ``cutoff_{i-1}..cutoff_i - 1``) has
    ``d_embed // div_val**i`` dimensions and its own projection to ``d_model``; the result
    is scaled by ``sqrt(d_model)``."""

    def __init__(self, config: TransfoXLConfig):
        super().__init__()
        self.n_token = config.vocab_size
        self.d_embed = config.d_embed
        self.d_proj = config.d_model
        self.div_val = config.div_val
        self.cutoff_ends = [0, *config.cutoffs, config.vocab_size]
        self.emb_scale = config.d_model**0.5
        self.emb_layers = nn.ModuleList()
        self.emb_projs = nn.ParameterList()
        if config.div_val == 1:
            self.emb_layers.append(nn.Embedding(config.vocab_size, config.d_embed))
            if config.d_model != config.d_embed:
                self.emb_projs.append(nn.Parameter(torch.zeros(config.d_model, config.d_embed)))
        else:
            for i in range(len(self.cutoff_ends) - 1):
                d_i = config.d_embed // (config.div_val**i)
                self.emb_layers.append(nn.Embedding(self.cutoff_ends[i + 1] - self.cutoff_ends[i], d_i))
                self.emb_projs.append(nn.Parameter(torch.zeros(config.d_model, d_i)))

    def forward(self, ids: torch.Tensor) -> torch.Tensor:
        flat = ids.reshape(-1)
        if self.div_val == 1:
            out = self.emb_layers[0](flat)
            if len(self.emb_projs):
                out = F.linear(out, self.emb_projs[0])
        else:
            out = torch.zeros(flat.numel(), self.d_proj, dtype=self.emb_projs[0].dtype, device=flat.device)
            for i, (emb, proj) in enumerate(zip(self.emb_layers, self.emb_projs, strict=True)):
                lo, hi = self.cutoff_ends[i], self.cutoff_ends[i + 1]
                at = ((flat >= lo) & (flat < hi)).nonzero().squeeze(-1)
                if at.numel():
                    out[at] = F.linear(emb(flat[at] - lo), proj)
        return (out * self.emb_scale).reshape(*ids.shape, self.d_proj)

    @torch.no_grad()
    def vocabulary(self, chunk: int = 65536) -> torch.Tensor:
        """The embedding of every id ``(vocab_size, d_model)``: what the model reads for each
        word, so HELM's (and this project's) Hopfield patterns."""
        dev = self.emb_layers[0].weight.device
        return torch.cat(
            [self(torch.arange(s, min(s + chunk, self.n_token), device=dev)) for s in range(0, self.n_token, chunk)]
        )


class _PositionalEmbedding(nn.Module):
    """Sinusoids of relative distances: ``[sin(d f), cos(d f)]``."""

    def __init__(self, d_model: int):
        super().__init__()
        self.register_buffer("inv_freq", 1 / (10000 ** (torch.arange(0.0, d_model, 2.0) / d_model)))

    def forward(self, distances: torch.Tensor) -> torch.Tensor:
        angles = torch.outer(distances.to(self.inv_freq.dtype), self.inv_freq)
        return torch.cat([angles.sin(), angles.cos()], -1)


class _RelativeAttention(nn.Module):
    def __init__(self, config: TransfoXLConfig):
        super().__init__()
        d, h, hd = config.d_model, config.n_head, config.d_head
        self.qkv_net = nn.Linear(d, 3 * h * hd, bias=False)
        self.o_net = nn.Linear(h * hd, d, bias=False)
        self.layer_norm = nn.LayerNorm(d, eps=config.layer_norm_epsilon)
        self.r_net = nn.Linear(d, h * hd, bias=False)
        if config.untie_r:
            self.r_r_bias = nn.Parameter(torch.zeros(h, hd))
            self.r_w_bias = nn.Parameter(torch.zeros(h, hd))


class _PositionwiseFF(nn.Module):
    def __init__(self, config: TransfoXLConfig):
        super().__init__()
        # indices 0 and 3 as in the checkpoints (Linear, ReLU, Dropout, Linear, Dropout)
        self.CoreNet = nn.Sequential(
            nn.Linear(config.d_model, config.d_inner),
            nn.ReLU(),
            nn.Identity(),
            nn.Linear(config.d_inner, config.d_model),
        )
        self.layer_norm = nn.LayerNorm(config.d_model, eps=config.layer_norm_epsilon)


class _Layer(nn.Module):
    def __init__(self, config: TransfoXLConfig):
        super().__init__()
        self.dec_attn = _RelativeAttention(config)
        self.pos_ff = _PositionwiseFF(config)


@dataclass
class TransfoXLOutput:
    last_hidden_state: torch.Tensor  # (B, T, d)
    hidden_states: tuple[torch.Tensor, ...] | None  # layers + 1 of (B, T, d): the inputs, then each layer's output
    mems: list[torch.Tensor]  # per layer (B, <= mem_len, d): the inputs of the last mem_len tokens


class TransfoXLModel(nn.Module):
    """The TransformerXL stack, batch-first, with Hugging Face's parameter names.

    :meth:`forward` runs ``T`` tokens of each sequence after the memory ``mems`` (the
    inputs of every layer for the tokens before, at most ``mem_len``; ``None``: empty) and
    returns the new memory: Hugging Face's ``TransfoXLModel.forward`` with
    ``inputs_embeds``, except that there ``mems=None`` means ``mem_len`` zero vectors that
    the tokens attend to, here no memory (an episode start). With ``band=True`` every
    token instead sees at most the ``mem_len`` tokens before it (``mem_len - 1`` with
    ``same_length``), whatever the segment: the function of feeding the tokens one at a
    time, computed in one pass (with ``same_length`` the two coincide).

    Args:
        config: the model's :class:`TransfoXLConfig`.

    Examples:
        >>> import torch
        >>> cfg = TransfoXLConfig(vocab_size=50, cutoffs=[10], div_val=2, d_model=16, d_embed=16, n_head=2,
        ...                       d_head=8, d_inner=32, n_layer=2, mem_len=4)
        >>> model = TransfoXLModel(cfg)
        >>> out = model(torch.randn(3, 5, 16))
        >>> out.last_hidden_state.shape, out.mems[0].shape
        (torch.Size([3, 5, 16]), torch.Size([3, 4, 16]))
    """

    def __init__(self, config: TransfoXLConfig):
        super().__init__()
        self.config = config
        self.mem_len = config.mem_len
        self.word_emb = AdaptiveEmbedding(config)
        if not config.untie_r:
            self.r_w_bias = nn.Parameter(torch.zeros(config.n_head, config.d_head))
            self.r_r_bias = nn.Parameter(torch.zeros(config.n_head, config.d_head))
        self.layers = nn.ModuleList(_Layer(config) for _ in range(config.n_layer))
        self.pos_emb = _PositionalEmbedding(config.d_model)

    def get_input_embeddings(self) -> AdaptiveEmbedding:
        return self.word_emb

    def vocabulary_embeddings(self) -> torch.Tensor:
        """``(vocab_size, d_model)``: the adaptive embedding of every id (see
        :meth:`AdaptiveEmbedding.vocabulary`)."""
        return self.word_emb.vocabulary()

    def relative_biases(self, layer: int) -> tuple[torch.Tensor, torch.Tensor]:
        """``(r_w_bias, r_r_bias)`` of a layer (shared by all when ``untie_r`` is false)."""
        att = self.layers[layer].dec_attn
        return (att.r_w_bias, att.r_r_bias) if self.config.untie_r else (self.r_w_bias, self.r_r_bias)

    def position_keys(self, layer: int, distances: torch.Tensor) -> torch.Tensor:
        """``r_net`` of the sinusoids of ``distances`` (clamped at ``clamp_len``): ``(D, H, hd)``."""
        c = self.config
        if c.clamp_len > 0:
            distances = distances.clamp(max=c.clamp_len)
        return self.layers[layer].dec_attn.r_net(self.pos_emb(distances)).view(-1, c.n_head, c.d_head)

    def forward(
        self,
        inputs_embeds: torch.Tensor,
        mems: list[torch.Tensor] | None = None,
        output_hidden_states: bool = False,
        band: bool = False,
        mem_len: int | None = None,
    ) -> TransfoXLOutput:
        """``inputs_embeds`` ``(B, T, d_model)``; ``mems`` per layer ``(B, M, d_model)``;
        ``mem_len`` overrides the config's memory length."""
        c = self.config
        mem_len = self.mem_len if mem_len is None else int(mem_len)
        b, t, d = inputs_embeds.shape
        if d != c.d_model:
            raise ValueError(f"TransfoXL expects embeddings of width {c.d_model}, got {d}")
        if mems is not None and len(mems) != c.n_layer:
            raise ValueError(f"mems has {len(mems)} layers, the model {c.n_layer}")
        mlen = 0 if mems is None else mems[0].shape[1]
        klen = mlen + t
        dev = inputs_embeds.device
        query_at = torch.arange(t, device=dev)[:, None] + mlen  # absolute position of each query
        key_at = torch.arange(klen, device=dev)[None, :]
        hidden = key_at > query_at  # the future
        if c.same_length:
            hidden |= key_at <= query_at - mem_len
        elif band:
            hidden |= key_at < query_at - mem_len
        distance = (query_at - key_at).clamp(min=0)  # (T, K); relative distance of each key
        heads, hd = c.n_head, c.d_head
        x = inputs_embeds
        hids = []
        for li, layer in enumerate(self.layers):
            hids.append(x)
            att, ff = layer.dec_attn, layer.pos_ff
            cat = x if mems is None else torch.cat([mems[li], x], 1)  # (B, K, d)
            w = (
                F.layer_norm(cat, (d,), att.layer_norm.weight, att.layer_norm.bias, c.layer_norm_epsilon)
                if c.pre_lnorm
                else cat
            )
            q, k, v = att.qkv_net(w).view(b, klen, 3, heads, hd).unbind(2)
            q = q[:, mlen:]  # (B, T, H, hd)
            r_w, r_r = self.relative_biases(li)
            rel = self.position_keys(li, torch.arange(klen, device=dev))  # (K distances, H, hd)
            ac = torch.einsum("bihd,bjhd->bhij", q + r_w, k)
            bd_all = torch.einsum("bihd,rhd->bhir", q + r_r, rel)  # by distance
            bd = bd_all.gather(-1, distance.expand(b, heads, t, klen))
            scores = ((ac + bd) / math.sqrt(hd)).masked_fill(hidden, float("-inf"))
            out = torch.einsum("bhij,bjhd->bihd", torch.softmax(scores, -1), v).reshape(b, t, heads * hd)
            out = att.o_net(out)
            if c.pre_lnorm:
                x = x + out
                x = x + ff.CoreNet(ff.layer_norm(x))
            else:
                x = att.layer_norm(x + out)
                x = ff.layer_norm(x + ff.CoreNet(x))
        with torch.no_grad():
            new_mems = [
                (h if mems is None else torch.cat([m, h], 1))[:, -mem_len:].detach()
                for m, h in zip(mems or [None] * len(hids), hids, strict=True)
            ]
        return TransfoXLOutput(
            last_hidden_state=x,
            hidden_states=(*hids, x) if output_hidden_states else None,
            mems=new_mems,
        )


def is_transfo_xl_dir(path: str | pathlib.Path) -> bool:
    """Whether ``path/config.json`` declares ``model_type: transfo-xl``."""
    config = pathlib.Path(path) / "config.json"
    try:
        return json.loads(config.read_text()).get("model_type") == "transfo-xl"
    except (OSError, ValueError, AttributeError):
        return False


def _read_weights(directory: pathlib.Path) -> dict[str, torch.Tensor]:
    for name in WEIGHT_FILES:
        path = directory / name
        if not path.is_file():
            continue
        try:
            if name.endswith(".safetensors"):
                from safetensors.torch import load_file

                return load_file(str(path))
            return torch.load(path, map_location="cpu", weights_only=True)
        except Exception as err:  # a truncated or foreign file: name it
            raise ValueError(f"cannot read TransfoXL weights {str(path)!r}: {err}") from err
    raise FileNotFoundError(
        f"TransfoXL directory {str(directory)!r} has no weights: expected one of {', '.join(WEIGHT_FILES)}"
    )


def load_transfo_xl(path: str | pathlib.Path) -> TransfoXLModel:
    """Loads a Hugging Face TransfoXL directory (offline), frozen and in eval mode.

    Reads ``config.json`` and ``model.safetensors`` or ``pytorch_model.bin`` in the
    original key layout, of a ``TransfoXLModel`` or of a ``TransfoXLLMHeadModel`` (keys
    ``transformer.*``; the adaptive softmax ``crit.*`` is not needed and skipped).

    Raises:
        FileNotFoundError: no ``config.json`` or no weight file.
        ValueError: a config of another model type, an unreadable weight file, or weights
            that do not fit the config (missing, unexpected or mis-shaped tensors, named).
    """
    directory = pathlib.Path(path)
    config_path = directory / "config.json"
    if not config_path.is_file():
        raise FileNotFoundError(f"TransfoXL directory {str(directory)!r} has no config.json")
    config = TransfoXLConfig.from_dict(json.loads(config_path.read_text()))
    state = _read_weights(directory)
    if any(k.startswith("transformer.") for k in state):
        state = {k[len("transformer.") :]: v for k, v in state.items() if k.startswith("transformer.")}
    model = TransfoXLModel(config)
    expected = model.state_dict()
    if not config.untie_r:  # some savers keep the shared biases under each layer too
        state = {k: v for k, v in state.items() if not k.endswith(("dec_attn.r_w_bias", "dec_attn.r_r_bias"))}
    missing = sorted(set(expected) - set(state) - {"pos_emb.inv_freq"})
    unexpected = sorted(set(state) - set(expected))
    wrong = sorted(k for k in set(state) & set(expected) if state[k].shape != expected[k].shape)
    if missing or unexpected or wrong:
        detail = "; ".join(
            f"{what}: {', '.join(keys[:5])}{' ...' if len(keys) > 5 else ''}"
            for what, keys in (("missing", missing), ("unexpected", unexpected), ("mis-shaped", wrong))
            if keys
        )
        raise ValueError(f"TransfoXL weights in {str(directory)!r} do not fit its config.json ({detail})")
    model.load_state_dict({**expected, **state})
    model.eval()
    model.requires_grad_(False)
    logger.info(
        "loaded %s (transfo-xl, %d layers, width %d, vocabulary %d)",
        directory,
        config.n_layer,
        config.d_model,
        config.vocab_size,
    )
    return model

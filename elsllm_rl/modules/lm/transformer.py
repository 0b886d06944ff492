"""BERT, RoBERTa and GPT-2 run one token per env per call, with per-env KV caches."""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from elsllm_rl.modules.lm.caches import DEFAULT_START_CACHE, KVCache, StartCache
from elsllm_rl.modules.lm.decode_linear import DecodeLinear, check_lm_dtype
from elsllm_rl.modules.lm.window import WindowSchedule

__all__ = ["IncrementalTransformer", "TransformerWeights"]


@dataclass
class _Block:
    qkv_w: torch.Tensor  # (3d, d)
    qkv_b: torch.Tensor
    out_w: torch.Tensor  # (d, d)
    out_b: torch.Tensor
    ln1_w: torch.Tensor
    ln1_b: torch.Tensor
    fc_w: torch.Tensor  # (ff, d)
    fc_b: torch.Tensor
    proj_w: torch.Tensor  # (d, ff)
    proj_b: torch.Tensor
    ln2_w: torch.Tensor
    ln2_b: torch.Tensor


@dataclass
class _DecodeBlock:
    """A block's four linear layers for the one-token step."""

    qkv: DecodeLinear
    out: DecodeLinear
    fc: DecodeLinear
    proj: DecodeLinear

    @classmethod
    def of(cls, blk: _Block, dtype: str = "float32") -> _DecodeBlock:
        return cls(
            DecodeLinear(blk.qkv_w, blk.qkv_b, dtype), DecodeLinear(blk.out_w, blk.out_b, dtype),
            DecodeLinear(blk.fc_w, blk.fc_b, dtype), DecodeLinear(blk.proj_w, blk.proj_b, dtype),
        )


@dataclass
class TransformerWeights:
    """The tensors of a BERT-style (post-LN) or GPT-2-style (pre-LN) stack, in one layout.

    Built from a Hugging Face base model by :meth:`from_hf`; the tensors are views of (or,
    for the fused QKV projection, copies of) the model's frozen parameters.
    """

    kind: str  # "post_ln" (BERT, RoBERTa) or "pre_ln" (GPT-2)
    num_heads: int
    eps: float
    activation: str  # "gelu" or "gelu_tanh"
    position: torch.Tensor  # (max_positions, d)
    position_offset: int
    type_embedding: torch.Tensor | None  # BERT's token-type 0 row
    emb_ln_w: torch.Tensor | None
    emb_ln_b: torch.Tensor | None
    final_ln_w: torch.Tensor | None
    final_ln_b: torch.Tensor | None
    blocks: list[_Block]

    @property
    def width(self) -> int:
        return self.position.shape[1]

    @property
    def max_positions(self) -> int:
        return self.position.shape[0] - self.position_offset

    @classmethod
    def from_hf(cls, model: torch.nn.Module) -> TransformerWeights:
        config = model.config
        mtype = config.model_type
        if mtype in ("bert", "roberta"):
            act = config.hidden_act
            if act not in ("gelu", "gelu_new", "gelu_pytorch_tanh"):
                raise ValueError(f"unsupported activation {act!r} for {mtype}")
            emb = model.embeddings
            blocks = []
            for layer in model.encoder.layer:
                att = layer.attention.self
                blocks.append(
                    _Block(
                        qkv_w=torch.cat([att.query.weight, att.key.weight, att.value.weight]).detach(),
                        qkv_b=torch.cat([att.query.bias, att.key.bias, att.value.bias]).detach(),
                        out_w=layer.attention.output.dense.weight.detach(),
                        out_b=layer.attention.output.dense.bias.detach(),
                        ln1_w=layer.attention.output.LayerNorm.weight.detach(),
                        ln1_b=layer.attention.output.LayerNorm.bias.detach(),
                        fc_w=layer.intermediate.dense.weight.detach(),
                        fc_b=layer.intermediate.dense.bias.detach(),
                        proj_w=layer.output.dense.weight.detach(),
                        proj_b=layer.output.dense.bias.detach(),
                        ln2_w=layer.output.LayerNorm.weight.detach(),
                        ln2_b=layer.output.LayerNorm.bias.detach(),
                    )
                )
            offset = (config.pad_token_id + 1) if mtype == "roberta" else 0
            return cls(
                kind="post_ln",
                num_heads=config.num_attention_heads,
                eps=config.layer_norm_eps,
                activation="gelu" if act == "gelu" else "gelu_tanh",
                position=emb.position_embeddings.weight.detach(),
                position_offset=offset,
                type_embedding=emb.token_type_embeddings.weight[0].detach(),
                emb_ln_w=emb.LayerNorm.weight.detach(),
                emb_ln_b=emb.LayerNorm.bias.detach(),
                final_ln_w=None,
                final_ln_b=None,
                blocks=blocks,
            )
        if mtype == "gpt2":
            blocks = []
            for block in model.h:
                # GPT-2's Conv1D stores (in, out): transpose to the (out, in) layout of nn.Linear.
                blocks.append(
                    _Block(
                        qkv_w=block.attn.c_attn.weight.detach().T.contiguous(),
                        qkv_b=block.attn.c_attn.bias.detach(),
                        out_w=block.attn.c_proj.weight.detach().T.contiguous(),
                        out_b=block.attn.c_proj.bias.detach(),
                        ln1_w=block.ln_1.weight.detach(),
                        ln1_b=block.ln_1.bias.detach(),
                        fc_w=block.mlp.c_fc.weight.detach().T.contiguous(),
                        fc_b=block.mlp.c_fc.bias.detach(),
                        proj_w=block.mlp.c_proj.weight.detach().T.contiguous(),
                        proj_b=block.mlp.c_proj.bias.detach(),
                        ln2_w=block.ln_2.weight.detach(),
                        ln2_b=block.ln_2.bias.detach(),
                    )
                )
            return cls(
                kind="pre_ln",
                num_heads=config.n_head,
                eps=config.layer_norm_epsilon,
                activation="gelu_tanh",
                position=model.wpe.weight.detach(),
                position_offset=0,
                type_embedding=None,
                emb_ln_w=None,
                emb_ln_b=None,
                final_ln_w=model.ln_f.weight.detach(),
                final_ln_b=model.ln_f.bias.detach(),
                blocks=blocks,
            )
        raise ValueError(f"no incremental kernel for model type {mtype!r}")


class IncrementalTransformer:
    """Runs a frozen BERT-style or GPT-2-style stack one token per env per call.

    State per env ``i`` (a :class:`~elsllm_rl.modules.lm.caches.KVCache`): the keys and
    values of its tokens in each layer, their count ``length[i]``, and their input
    embeddings (``history``, for re-encodes). A call appends one token to every env named
    in ``rows``; :meth:`reset` empties the caches of the envs in a mask.

    The context follows a :class:`~elsllm_rl.modules.lm.window.WindowSchedule`: at most
    ``window`` tokens; when env ``i``'s cache is full its most recent ``keep`` tokens are
    re-encoded from ``history`` at positions ``0..keep-1`` (a full causal pass,
    :meth:`encode`). The belief is the LM's hidden state over the last ``keep..window``
    tokens of the episode (all of it for episodes shorter than the window).

    A step runs a path for exactly one token: the linear weights pre-transposed
    (``addmm``, :class:`~elsllm_rl.modules.lm.decode_linear.DecodeLinear`), the new keys
    and values written as contiguous rows and no ``(T, S)`` mask; it computes what
    :meth:`encode` does for ``T = 1`` (equal within float rounding).

    Args:
        weights: the model's tensors (:meth:`TransformerWeights.from_hf`).
        window: the context bound ``W`` (at most the model's position limit).
        keep: tokens kept at a re-encode (default ``window // 4``: a third of a token
            pass extra per step on average, and at least ``window / 4`` tokens of context).
        layer: which hidden state is the belief: ``-1`` (default) the last (after the
            final LayerNorm for GPT-2, as Hugging Face's ``last_hidden_state``), ``k`` in
            ``1..num_layers`` the output of block ``k`` (only blocks up to ``k`` run).
        start_cache: remember this many episode-start passes
            (:class:`~elsllm_rl.modules.lm.caches.StartCache`; ``0``: off; default 1024).
        lm_dtype: precision of the step's linear layers: ``"float32"`` (default, exact),
            ``"bfloat16"`` (bf16 weights and inputs, float32 accumulation; fast only where
            the CPU has bf16 instructions) or ``"int8"`` (int8 weights, dynamic activation
            quantization). Opt-in: it changes the belief slightly (docs/benchmarks.md gives
            the fidelity). Attention, layer norms, the KV caches and window re-encodes stay
            float32.
    """

    def __init__(
        self, weights: TransformerWeights, window: int, keep: int | None = None, layer: int = -1,
        start_cache: int = DEFAULT_START_CACHE, lm_dtype: str = "float32",
    ):
        device = weights.position.device
        check_lm_dtype(lm_dtype, device)
        n_layers = len(weights.blocks)
        if window < 2:
            raise ValueError(f"window must be >= 2, got {window}")
        if window > weights.max_positions:
            raise ValueError(
                f"window={window} exceeds the model's {weights.max_positions} positions; "
                f"pass a window of at most {weights.max_positions}"
            )
        self.schedule = WindowSchedule(window, max(1, window // 4) if keep is None else keep)
        if layer == -1:
            layer = n_layers
        if not 1 <= layer <= n_layers:
            raise ValueError(f"layer must be -1 or in 1..{n_layers}, got {layer}")
        self.layer = layer
        self.width = weights.width
        self.heads = weights.num_heads
        self.head_dim = self.width // self.heads
        self.lm_dtype = lm_dtype
        self.start_cache = StartCache(start_cache)
        self.cache = KVCache(layer, self.heads, window, self.head_dim, device)
        self.history = torch.zeros(0, window, self.width, device=device)
        self.weights = weights
        self._set_blocks(weights)
        self._final_norm = weights.final_ln_w is not None and layer == n_layers

    @property
    def window(self) -> int:
        return self.schedule.window

    @property
    def keep(self) -> int:
        return self.schedule.keep

    @property
    def device(self) -> torch.device:
        return self.cache.device

    @property
    def batch_size(self) -> int:
        return self.cache.batch_size

    @property
    def length(self) -> torch.Tensor:
        return self.cache.length

    def refresh(self, weights: TransformerWeights) -> None:
        """Uses new weights (of the same architecture): a trained LM after an update, or
        the same LM moved to another device (the per-env caches follow it)."""
        device = weights.position.device
        check_lm_dtype(self.lm_dtype, device)
        self.cache.to(device)
        self.history = self.history.to(device)
        self.weights = weights
        self._set_blocks(weights)

    def _set_blocks(self, weights: TransformerWeights) -> None:
        self.start_cache.clear()  # computed with the old weights
        self._blocks = weights.blocks[: self.layer]
        self._decode_blocks = [_DecodeBlock.of(b, self.lm_dtype) for b in self._blocks]

    def tensors(self) -> dict[str, torch.Tensor]:
        """Every tensor the kernel computes with: weights, their step layouts, caches."""
        out = {f"cache.{k}": v for k, v in self.cache.tensors().items()}
        out["history"] = self.history
        w = self.weights
        for name in ("position", "type_embedding", "emb_ln_w", "emb_ln_b", "final_ln_w", "final_ln_b"):
            if isinstance(getattr(w, name), torch.Tensor):
                out[f"weights.{name}"] = getattr(w, name)
        for i, blk in enumerate(w.blocks):
            out.update({f"block{i}.{k}": v for k, v in vars(blk).items()})
        for i, fast in enumerate(self._decode_blocks):
            for name in ("qkv", "out", "fc", "proj"):
                out.update({f"decode{i}.{name}.{k}": v for k, v in getattr(fast, name).tensors().items()})
        return out

    # ------------------------------------------------------------------ state
    def allocate(self, batch_size: int) -> None:
        """(Re)allocates empty caches for ``batch_size`` envs."""
        self.cache.allocate(batch_size)
        self.history = torch.zeros(batch_size, self.window, self.width, device=self.device)

    def reset(self, mask: torch.Tensor) -> None:
        """Empties the caches of the envs where ``mask`` (shape ``(batch,)``) is ``True``."""
        self.cache.reset(mask)

    # ------------------------------------------------------------------ compute
    def _act(self, x: torch.Tensor) -> torch.Tensor:
        return F.gelu(x) if self.weights.activation == "gelu" else F.gelu(x, approximate="tanh")

    def _embed(self, e: torch.Tensor, positions: torch.Tensor) -> torch.Tensor:
        w = self.weights
        h = e + w.position[positions + w.position_offset]
        if w.type_embedding is not None:
            h = h + w.type_embedding
        if w.emb_ln_w is not None:
            h = F.layer_norm(h, (self.width,), w.emb_ln_w, w.emb_ln_b, w.eps)
        return h

    def encode(self, e: torch.Tensor, start: torch.Tensor, rows: torch.Tensor | None) -> torch.Tensor:
        """Causal pass of ``T`` new tokens per env at cache slots ``start..start+T-1``.

        ``e``: ``(N, T, d)``; ``start``: ``(N,)``; ``rows``: the envs (``None``: all, in
        place in the caches). Writes their keys and values and returns the belief hidden
        state ``(N, T, d)``; the token counts are the caller's to advance.
        """
        n, t, d = e.shape
        dev = e.device
        slots = start[:, None] + torch.arange(t, device=dev)  # (N, T)
        h = self._embed(e, slots)
        env_idx = torch.arange(n, device=dev)[:, None].expand(n, t)
        # Attend over the occupied slots only: 0..max(slot).
        span = int(slots.max()) + 1
        hidden_slot = (torch.arange(span, device=dev)[None, None, :] > slots[:, :, None]).unsqueeze(1)  # (N,1,T,S)
        hidden_slot = hidden_slot.expand(n, self.heads, t, span).reshape(n * self.heads, t, span)
        scale = self.head_dim**-0.5
        w = self.weights
        cache = self.cache
        for li, blk in enumerate(self._blocks):
            keys = cache.keys[li] if rows is None else cache.keys[li][rows]
            values = cache.values[li] if rows is None else cache.values[li][rows]
            x = F.layer_norm(h, (d,), blk.ln1_w, blk.ln1_b, w.eps) if w.kind == "pre_ln" else h
            qkv = F.linear(x, blk.qkv_w, blk.qkv_b).view(n, t, 3, self.heads, self.head_dim)
            q = qkv[:, :, 0].transpose(1, 2)  # (N, H, T, hd)
            keys[env_idx, :, slots] = qkv[:, :, 1]
            values[env_idx, :, slots] = qkv[:, :, 2]
            k_used = keys[:, :, :span].reshape(n * self.heads, span, self.head_dim)
            v_used = values[:, :, :span].reshape(n * self.heads, span, self.head_dim)
            scores = torch.bmm(q.reshape(n * self.heads, t, self.head_dim), k_used.transpose(1, 2)) * scale
            probs = torch.softmax(scores.masked_fill_(hidden_slot, float("-inf")), dim=-1)
            att = torch.bmm(probs, v_used).view(n, self.heads, t, self.head_dim)
            att = F.linear(att.transpose(1, 2).reshape(n, t, d), blk.out_w, blk.out_b)
            if w.kind == "pre_ln":
                h = h + att
                x = F.layer_norm(h, (d,), blk.ln2_w, blk.ln2_b, w.eps)
                h = h + F.linear(self._act(F.linear(x, blk.fc_w, blk.fc_b)), blk.proj_w, blk.proj_b)
            else:
                h = F.layer_norm(h + att, (d,), blk.ln1_w, blk.ln1_b, w.eps)
                ff = F.linear(self._act(F.linear(h, blk.fc_w, blk.fc_b)), blk.proj_w, blk.proj_b)
                h = F.layer_norm(h + ff, (d,), blk.ln2_w, blk.ln2_b, w.eps)
            if rows is not None:
                cache.keys[li][rows] = keys
                cache.values[li][rows] = values
        if self._final_norm:
            h = F.layer_norm(h, (d,), w.final_ln_w, w.final_ln_b, w.eps)
        return h

    def _decode(self, e: torch.Tensor, length: torch.Tensor, rows: torch.Tensor | None) -> torch.Tensor:
        """One new token per env at cache slot ``length``.

        ``e``: ``(N, d)``; ``length``: ``(N,)`` (each env's slot); ``rows``: the envs
        (``None``: all, in order). Returns the belief hidden state ``(N, d)``.
        """
        n, d = e.shape
        heads, hd = self.heads, self.head_dim
        w = self.weights
        h = self._embed(e, length)
        span = int(length.max()) + 1
        # the keys at slots beyond an env's own length are stale: -inf before the softmax
        dev = e.device
        hidden = torch.arange(span, device=dev)[None, :] > length[:, None]  # (N, S)
        bias = torch.zeros(n, 1, span, device=dev).masked_fill_(hidden[:, None], float("-inf"))
        env_rows = torch.arange(n, device=dev) if rows is None else rows
        # the new key/value of env r, head j goes to row r*H + j, slot length[r] of the flat cache
        flat_rows = (env_rows[:, None] * heads + torch.arange(heads, device=dev)).reshape(-1)
        flat_slots = length.repeat_interleave(heads)
        scale = torch.tensor(hd**-0.5, device=dev)
        for li, (blk, fast) in enumerate(zip(self._blocks, self._decode_blocks, strict=True)):
            x = F.layer_norm(h, (d,), blk.ln1_w, blk.ln1_b, w.eps) if w.kind == "pre_ln" else h
            q, k, v = fast.qkv(x).view(n, 3, heads, hd).unbind(1)
            keys, values = self.cache.keys[li], self.cache.values[li]
            b = keys.shape[0]
            keys.view(b * heads, self.window, hd)[flat_rows, flat_slots] = k.reshape(n * heads, hd)
            values.view(b * heads, self.window, hd)[flat_rows, flat_slots] = v.reshape(n * heads, hd)
            k_used = keys[:, :, :span] if rows is None else keys[rows, :, :span]  # (N, H, S, hd)
            v_used = values[:, :, :span] if rows is None else values[rows, :, :span]
            scores = torch.matmul(q.unsqueeze(2), k_used.transpose(-1, -2)).squeeze(2)  # (N, H, S)
            probs = torch.softmax(torch.addcmul(bias, scores, scale), dim=-1)
            att = torch.matmul(probs.unsqueeze(2), v_used).reshape(n, d)
            att = fast.out(att)
            if w.kind == "pre_ln":
                h = h + att
                x = F.layer_norm(h, (d,), blk.ln2_w, blk.ln2_b, w.eps)
                h = fast.proj(self._act(fast.fc(x)), residual=h)
            else:
                h = F.layer_norm(h + att, (d,), blk.ln1_w, blk.ln1_b, w.eps)
                ff = fast.proj(self._act(fast.fc(h)))
                h = F.layer_norm(h + ff, (d,), blk.ln2_w, blk.ln2_b, w.eps)
        if self._final_norm:
            h = F.layer_norm(h, (d,), w.final_ln_w, w.final_ln_b, w.eps)
        return h

    @torch.no_grad()
    def step(self, e: torch.Tensor, rows: torch.Tensor | None = None) -> torch.Tensor:
        """Appends one embedded token per env and returns the belief.

        Args:
            e: ``(N, d)`` aligned embeddings of the new tokens.
            rows: ``(N,)`` indices of the envs they belong to (``None``: all envs, ``N`` =
                the allocated batch).

        Returns:
            ``(N, d)`` hidden states.
        """
        e, rows, env_rows = self.cache.step_inputs(e, rows, self.width)
        length = self.admit(e, rows, env_rows)
        h = self.start_cache.step(e, length, env_rows, rows, self.cache, self._decode)
        self.cache.advance(env_rows)
        return h

    def admit(self, e: torch.Tensor, rows: torch.Tensor | None, env_rows: torch.Tensor) -> torch.Tensor:
        """Makes room for one new token per env (a window re-encode where the cache is
        full) and records it in ``history``; returns each env's cache slot for it."""
        length = self.length if rows is None else self.length[rows]
        full = self.schedule.is_full(length)
        if bool(full.any()):
            self._reencode(full.nonzero().squeeze(-1) if rows is None else rows[full])
            length = self.length if rows is None else self.length[rows]
        self.history[env_rows, length] = e
        return length

    def _reencode(self, rows: torch.Tensor) -> None:
        """Re-encodes the last ``keep`` tokens of full envs at positions ``0..keep-1``."""
        recent = self.history[rows, self.window - self.keep :].clone()
        self.history[rows, : self.keep] = recent
        self.encode(recent, torch.zeros(len(rows), dtype=torch.long, device=self.device), rows)
        self.cache.length[rows] = self.keep

    @staticmethod
    def flops_per_token(weights: TransformerWeights, context: int, layers: int | None = None) -> float:
        """Multiply-adds x2 of one new token through the stack with ``context`` cached tokens."""
        d = weights.width
        blocks = weights.blocks[: layers or len(weights.blocks)]
        ff = blocks[0].fc_w.shape[0]
        per_layer = 2 * (3 * d * d + d * d + 2 * d * ff) + 2 * 2 * context * d
        return float(per_layer * len(blocks))


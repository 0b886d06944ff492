"""TransformerXL run one token per env per call, its segment memory as the incremental state."""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from elsllm_rl.modules.lm.caches import DEFAULT_START_CACHE, KVCache, StartCache
from elsllm_rl.modules.lm.decode_linear import DecodeLinear, check_lm_dtype
from elsllm_rl.modules.lm.transfo_xl import TransfoXLConfig, TransfoXLModel

__all__ = ["IncrementalTransfoXL", "TransfoXLWeights"]


@dataclass
class _TransfoXLBlock:
    qkv_w: torch.Tensor
    out_w: torch.Tensor
    r_w_bias: torch.Tensor
    r_r_bias: torch.Tensor
    ln1_w: torch.Tensor  # the attention's LayerNorm
    ln1_b: torch.Tensor
    fc_w: torch.Tensor
    fc_b: torch.Tensor
    proj_w: torch.Tensor
    proj_b: torch.Tensor
    ln2_w: torch.Tensor  # the feed-forward's LayerNorm
    ln2_b: torch.Tensor
    r_net_w: torch.Tensor


@dataclass
class TransfoXLWeights:
    """The frozen tensors of a :class:`~elsllm_rl.modules.lm.transfo_xl.TransfoXLModel`."""

    config: TransfoXLConfig
    inv_freq: torch.Tensor
    blocks: list[_TransfoXLBlock]

    @property
    def width(self) -> int:
        return self.config.d_model

    @property
    def device(self) -> torch.device:
        return self.inv_freq.device

    @classmethod
    def from_model(cls, model: TransfoXLModel) -> TransfoXLWeights:
        blocks = []
        for li, layer in enumerate(model.layers):
            att, ff = layer.dec_attn, layer.pos_ff
            r_w, r_r = model.relative_biases(li)
            blocks.append(_TransfoXLBlock(
                qkv_w=att.qkv_net.weight.detach(), out_w=att.o_net.weight.detach(),
                r_w_bias=r_w.detach(), r_r_bias=r_r.detach(),
                ln1_w=att.layer_norm.weight.detach(), ln1_b=att.layer_norm.bias.detach(),
                fc_w=ff.CoreNet[0].weight.detach(), fc_b=ff.CoreNet[0].bias.detach(),
                proj_w=ff.CoreNet[3].weight.detach(), proj_b=ff.CoreNet[3].bias.detach(),
                ln2_w=ff.layer_norm.weight.detach(), ln2_b=ff.layer_norm.bias.detach(),
                r_net_w=att.r_net.weight.detach(),
            ))
        return cls(config=model.config, inv_freq=model.pos_emb.inv_freq.detach(), blocks=blocks)


class IncrementalTransfoXL:
    """TransformerXL one token per env per call, with ``mem_len`` tokens of memory per env.

    The state of env ``i`` is its segment memory: for every layer, the keys and values of
    its last ``window`` tokens (TransformerXL's memory holds the layers' inputs; their keys
    and values are a per-token function of them, so keeping those is the same and saves
    recomputing them), in a ring of ``window + 1`` slots with the new token (a
    :class:`~elsllm_rl.modules.lm.caches.KVCache` whose ``length`` counts the env's steps).
    Positions are relative, so nothing is ever re-encoded: a step costs the same however
    long the episode, bounded by ``window``. :meth:`reset` clears the memory of the envs in
    a mask (their next token starts with none, as a fresh episode; Hugging Face's
    ``mems=None`` would attend to ``mem_len`` zero vectors instead).

    The result equals :class:`~elsllm_rl.modules.lm.transfo_xl.TransfoXLModel` fed one
    token at a time with memory, and its ``band=True`` pass over the whole episode
    (within float rounding).

    Args:
        weights: the model's tensors (:meth:`TransfoXLWeights.from_model`).
        window: the memory length ``mem_len`` in tokens (``>= 1``); a token attends to the
            ``window`` before it and itself (``window`` tokens in all with ``same_length``).
        layer: ``-1`` (the last) or ``k`` in ``1..n_layer``: the output of layer ``k``.
        start_cache: remember this many episode-start passes
            (:class:`~elsllm_rl.modules.lm.caches.StartCache`).
        lm_dtype: precision of the step's linear layers (``"float32"``, ``"bfloat16"``,
            ``"int8"``, as for the other families).

    Examples:
        >>> import torch
        >>> from elsllm_rl.modules.lm.transfo_xl import TransfoXLConfig, TransfoXLModel
        >>> cfg = TransfoXLConfig(vocab_size=50, cutoffs=[10], div_val=2, d_model=16, d_embed=16, n_head=2,
        ...                       d_head=8, d_inner=32, n_layer=2, mem_len=4)
        >>> model = TransfoXLModel(cfg).eval()
        >>> kernel = IncrementalTransfoXL(TransfoXLWeights.from_model(model), window=4)
        >>> kernel.allocate(3)
        >>> e = torch.randn(3, 7, 16)
        >>> steps = torch.stack([kernel.step(e[:, t]) for t in range(7)], 1)
        >>> ref = model(e, band=True, mem_len=4).last_hidden_state
        >>> bool(torch.allclose(steps, ref, atol=1e-5))
        True
    """

    def __init__(
        self,
        weights: TransfoXLWeights,
        window: int,
        layer: int = -1,
        start_cache: int = DEFAULT_START_CACHE,
        lm_dtype: str = "float32",
    ):
        check_lm_dtype(lm_dtype, weights.device)
        if int(window) < 1:
            raise ValueError(f"window (TransfoXL's mem_len) must be >= 1, got {window}")
        n_layers = len(weights.blocks)
        if layer == -1:
            layer = n_layers
        if not 1 <= layer <= n_layers:
            raise ValueError(f"layer must be -1 or in 1..{n_layers}, got {layer}")
        c = weights.config
        self.window = int(window)
        self.slots = self.window + 1
        self.layer = layer
        self.width = c.d_model
        self.heads = c.n_head
        self.head_dim = c.d_head
        self.lm_dtype = lm_dtype
        self.start_cache = StartCache(start_cache)
        self.cache = KVCache(layer, self.heads, self.slots, self.head_dim, weights.device)
        self._max_distance = self.window - 1 if c.same_length else self.window
        self.weights = weights
        self._set_blocks(weights)

    @property
    def device(self) -> torch.device:
        return self.cache.device

    @property
    def batch_size(self) -> int:
        return self.cache.batch_size

    @property
    def length(self) -> torch.Tensor:
        return self.cache.length

    def refresh(self, weights: TransfoXLWeights) -> None:
        """The same LM's weights on another device (the per-env memory follows)."""
        check_lm_dtype(self.lm_dtype, weights.device)
        self.cache.to(weights.device)
        self.weights = weights
        self._set_blocks(weights)

    def _set_blocks(self, weights: TransfoXLWeights) -> None:
        self.start_cache.clear()
        c = weights.config
        self._blocks = weights.blocks[: self.layer]
        self._decode_blocks = []
        self._position_keys = []
        distances = torch.arange(self.slots, device=weights.device)
        if c.clamp_len > 0:
            distances = distances.clamp(max=c.clamp_len)
        angles = torch.outer(distances.to(weights.inv_freq.dtype), weights.inv_freq)
        sinusoids = torch.cat([angles.sin(), angles.cos()], -1)  # (slots, d)
        for blk in self._blocks:
            no_bias = torch.zeros(blk.qkv_w.shape[0], device=weights.device)
            self._decode_blocks.append(
                (
                    DecodeLinear(blk.qkv_w, no_bias, self.lm_dtype),
                    DecodeLinear(blk.out_w, torch.zeros(blk.out_w.shape[0], device=weights.device), self.lm_dtype),
                    DecodeLinear(blk.fc_w, blk.fc_b, self.lm_dtype),
                    DecodeLinear(blk.proj_w, blk.proj_b, self.lm_dtype),
                )
            )
            # r_net of the sinusoid of every distance 0..window, as (H, hd, distance) for one matmul a step
            rel = F.linear(sinusoids, blk.r_net_w).view(self.slots, self.heads, self.head_dim)
            self._position_keys.append(rel.permute(1, 2, 0).contiguous())

    def tensors(self) -> dict[str, torch.Tensor]:
        """Every tensor the kernel computes with: weights, their step layouts, caches."""
        out = {f"cache.{k}": v for k, v in self.cache.tensors().items()}
        out["weights.inv_freq"] = self.weights.inv_freq
        for i, blk in enumerate(self.weights.blocks):
            out.update({f"block{i}.{k}": v for k, v in vars(blk).items()})
        for i, linears in enumerate(self._decode_blocks):
            for j, lin in enumerate(linears):
                out.update({f"decode{i}.{j}.{k}": v for k, v in lin.tensors().items()})
        out.update({f"position_keys{i}": t for i, t in enumerate(self._position_keys)})
        return out

    def allocate(self, batch_size: int) -> None:
        """(Re)allocates empty memories for ``batch_size`` envs."""
        self.cache.allocate(batch_size)

    def reset(self, mask: torch.Tensor) -> None:
        """Clears the memory of the envs where ``mask`` is ``True``."""
        self.cache.reset(mask)

    @torch.no_grad()
    def step(self, e: torch.Tensor, rows: torch.Tensor | None = None) -> torch.Tensor:
        """Appends one embedded token per env (``(N, d)``; ``rows``: their envs, ``None``
        for all) and returns the belief ``(N, d)``. The ring never fills: an env's slot is
        its step count modulo ``window + 1``."""
        e, rows, env_rows = self.cache.step_inputs(e, rows, self.width)
        length = self.length if rows is None else self.length[rows]
        h = self.start_cache.step(e, length, env_rows, rows, self.cache, self._pass)
        self.cache.advance(env_rows)
        return h

    def _pass(self, e: torch.Tensor, length: torch.Tensor, rows: torch.Tensor | None) -> torch.Tensor:
        n, d = e.shape
        heads, hd, slots = self.heads, self.head_dim, self.slots
        c = self.weights.config
        dev = e.device
        span = min(slots, int(length.max()) + 1)  # slots in use by any of these envs
        slot = torch.remainder(length, slots)
        distance = torch.remainder(length[:, None] - torch.arange(span, device=dev)[None, :], slots)  # (N, S)
        visible = distance <= length.clamp(max=self._max_distance)[:, None]
        bias = torch.zeros(n, 1, span, device=dev).masked_fill_(~visible[:, None], float("-inf"))
        gather_at = distance[:, None, :].expand(n, heads, span)
        env_rows = torch.arange(n, device=dev) if rows is None else rows
        flat_rows = (env_rows[:, None] * heads + torch.arange(heads, device=dev)).reshape(-1)
        flat_slots = slot.repeat_interleave(heads)
        scale = hd**-0.5
        eps = c.layer_norm_epsilon
        x = e
        for li, (blk, (qkv, out, fc, proj)) in enumerate(zip(self._blocks, self._decode_blocks, strict=True)):
            xn = F.layer_norm(x, (d,), blk.ln1_w, blk.ln1_b, eps) if c.pre_lnorm else x
            q, k, v = qkv(xn).view(n, 3, heads, hd).unbind(1)
            keys, values = self.cache.keys[li], self.cache.values[li]
            b = keys.shape[0]
            keys.view(b * heads, slots, hd)[flat_rows, flat_slots] = k.reshape(n * heads, hd)
            values.view(b * heads, slots, hd)[flat_rows, flat_slots] = v.reshape(n * heads, hd)
            k_used = keys[:, :, :span] if rows is None else keys[rows, :, :span]  # (N, H, S, hd)
            v_used = values[:, :, :span] if rows is None else values[rows, :, :span]
            content = torch.matmul((q + blk.r_w_bias).unsqueeze(2), k_used.transpose(-1, -2)).squeeze(2)  # (N, H, S)
            by_distance = torch.matmul((q + blk.r_r_bias).transpose(0, 1), self._position_keys[li])
            position = by_distance.transpose(0, 1).gather(-1, gather_at)  # (N, H, S)
            probs = torch.softmax(torch.add(content, position).mul_(scale).add_(bias), dim=-1)
            att = out(torch.matmul(probs.unsqueeze(2), v_used).reshape(n, heads * hd))
            if c.pre_lnorm:
                x = x + att
                x = proj(torch.relu(fc(F.layer_norm(x, (d,), blk.ln2_w, blk.ln2_b, eps))), residual=x)
            else:
                x = F.layer_norm(x + att, (d,), blk.ln1_w, blk.ln1_b, eps)
                x = F.layer_norm(x + proj(torch.relu(fc(x))), (d,), blk.ln2_w, blk.ln2_b, eps)
        return x

    @staticmethod
    def flops_per_token(weights: TransfoXLWeights, context: int, layers: int | None = None) -> float:
        """Multiply-adds x2 of one new token through the stack with ``context`` tokens of memory."""
        c = weights.config
        inner = c.n_head * c.d_head
        per_layer = 2 * (3 * c.d_model * inner + inner * c.d_model + 2 * c.d_model * c.d_inner)
        per_layer += 2 * inner * (context + 1) * 3  # content scores, position scores, the value mix
        return float(per_layer * len(weights.blocks[: layers or len(weights.blocks)]))

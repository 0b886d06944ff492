"""The LM as a TensorDictModule with per-env incremental state: frozen, or trained (TrainLLM)."""
from __future__ import annotations

import logging
import os

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from elsllm_rl.device import resolve_device
from elsllm_rl.modules.lm.caches import DEFAULT_START_CACHE
from elsllm_rl.modules.lm.decode_linear import cpu_supports_bf16
from elsllm_rl.modules.lm.families import DEFAULT_WINDOW, family_of
from elsllm_rl.modules.lm.loading import load_hf_model
from elsllm_rl.modules.lm.window import WindowSchedule

__all__ = ["DEFAULT_WINDOW", "FrozenLanguageModel", "LanguageModel", "TrainableLanguageModel"]

logger = logging.getLogger(__name__)


class LanguageModel(TensorDictModuleBase):
    """An LM run incrementally: one token per env per call (what the frozen and the trained LM share).

    Reads the aligned embeddings ``lm_input`` (``(N, d_emb)``) and writes the belief
    ``(N, d_emb)``. Optional entries: ``env_index`` (which envs the ``N`` rows are; default
    all envs, in order) and ``is_init`` (empty those envs' caches before adding the token,
    i.e. an episode starts). The per-env state is allocated on first use for the batch
    seen, and can be re-allocated with :meth:`allocate`.

    The model's family (:func:`~elsllm_rl.modules.lm.families.family_of`: BERT, RoBERTa,
    GPT-2, or TransfoXL) supplies the incremental kernel
    (:class:`~elsllm_rl.modules.lm.protocol.IncrementalLM`), the full-sequence pass and
    the vocabulary; this module knows no family by name. Use :class:`FrozenLanguageModel`
    or :class:`TrainableLanguageModel`.

    Args:
        model: the Hugging Face (or TransfoXL) base model to run.
        shared: ``model`` is the process-wide cached frozen model of ``lm_name``: it is
            never changed in place (moving the module swaps in the cached copy on the
            target device).
        lm_name: what ``model`` was loaded from (``"minilm"``, ``"tiny"``, a directory).
        seed: initialisation seed of the tiny configs.
        window: context bound ``W`` in tokens. ``None`` (default): 128, or the model's
            position limit if that is smaller (said in one log line); for a TransfoXL the
            segment memory ``mem_len`` (128 or the config's if smaller; HELM used 511). An
            explicit window beyond the limit raises ``ValueError``.
        keep: tokens kept when the window is re-encoded (default ``W // 4``; a TransfoXL has none).
        layer: the hidden state used as belief (``-1``: last).
        in_keys: ``[embedding_key]``, default ``["lm_input"]``.
        out_keys: ``[belief_key]``, default ``["belief"]``.
        env_index_key: default ``"env_index"``.
        is_init_key: default ``"is_init"``.
        start_cache: episode-start passes remembered (default 1024; ``0``: off); see
            :class:`~elsllm_rl.modules.lm.caches.StartCache`.
        lm_dtype: ``"float32"`` (default), ``"bfloat16"`` or ``"int8"`` linear layers in
            the step (opt-in reduced precision). A bf16 request on a CPU without bf16
            instructions logs that it will be slow; int8 is CPU-only.
    """

    def __init__(
        self,
        model: torch.nn.Module,
        *,
        shared: bool,
        lm_name: str,
        seed: int = 0,
        window: int | None = None,
        keep: int | None = None,
        layer: int = -1,
        in_keys: list[NestedKey] | None = None,
        out_keys: list[NestedKey] | None = None,
        env_index_key: NestedKey = "env_index",
        is_init_key: NestedKey = "is_init",
        start_cache: int = DEFAULT_START_CACHE,
        lm_dtype: str = "float32",
    ):
        super().__init__()
        self.in_keys = ["lm_input"] if in_keys is None else list(in_keys)
        self.out_keys = ["belief"] if out_keys is None else list(out_keys)
        self.env_index_key = env_index_key
        self.is_init_key = is_init_key
        self.lm_name = str(lm_name)
        self._seed = seed
        self._shared_model = shared
        self.hf_model = model
        self.device = next(model.parameters()).device
        if lm_dtype == "bfloat16" and self.device.type == "cpu" and not cpu_supports_bf16():
            logger.warning("lm_dtype='bfloat16': this CPU has no bf16 instructions (AVX512-BF16 or AMX); "
                           "bf16 matmuls are emulated and slower than float32")
        self.family = family_of(model)
        self.kernel = self.family.kernel(model, window, keep, layer, start_cache, lm_dtype)

    @property
    def width(self) -> int:
        return self.kernel.width

    @property
    def window(self) -> int:
        return self.kernel.window

    @property
    def schedule(self) -> WindowSchedule | None:
        """The kernel's re-encode schedule (``None`` for a sliding memory, which has none)."""
        return self.family.schedule(self.kernel)

    @property
    def input_embeddings(self) -> torch.Tensor:
        """The LM's input-embedding matrix ``E`` (``(|V|, d_emb)``): the Hopfield patterns."""
        return self.family.vocabulary(self.hf_model)

    def _apply(self, fn, recurse: bool = True):
        # ``.to(device)``, ``.cuda()``, ``.cpu()``: the kernel and its caches follow the weights.
        # The cached frozen model is shared by every LanguageModel of the process, so it is
        # swapped for its cached copy on the target device rather than moved in place.
        target = fn(torch.zeros(1)).device
        if self._shared_model:
            if target != self.device:
                self.hf_model = load_hf_model(self.lm_name, self._seed, str(target))
        else:
            super()._apply(fn, recurse)
        if target != self.device:
            self.device = target
            self.refresh()
        return self

    def allocate(self, batch_size: int) -> None:
        self.kernel.allocate(batch_size)

    def refresh(self) -> None:
        """Re-reads the model's weights into the incremental kernel (after training it, or moving it)."""
        self.kernel.refresh(self.family.weights(self.hf_model))

    def reset(self, mask: torch.Tensor) -> None:
        self.kernel.reset(mask)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        e = tensordict.get(self.in_keys[0])
        lead = e.shape[:-1]
        e = e.reshape(-1, e.shape[-1])
        rows = tensordict.get(self.env_index_key, None)
        if rows is not None:
            rows = rows.reshape(-1).long()
            if self.kernel.batch_size == 0 or int(rows.max()) >= self.kernel.batch_size:
                raise RuntimeError(
                    f"env_index up to {int(rows.max())} but state for {self.kernel.batch_size} envs; call allocate()"
                )
        elif self.kernel.batch_size != e.shape[0]:
            self.kernel.allocate(e.shape[0])
        is_init = tensordict.get(self.is_init_key, None)
        if is_init is not None:
            init = is_init.reshape(-1).bool()
            mask = torch.zeros(self.kernel.batch_size, dtype=torch.bool, device=init.device)
            mask[rows if rows is not None else torch.arange(len(init), device=init.device)] = init
            self.kernel.reset(mask)
        h = self.kernel.step(e, rows)
        tensordict.set(self.out_keys[0], h.reshape(*lead, -1))
        return tensordict

    def sequence(self, embeddings: torch.Tensor) -> torch.Tensor:
        """The model's full causal pass over ``(N, T, d)`` embeddings: the belief-layer
        hidden states ``(N, T, d)`` at positions ``0..T-1``.

        What the incremental steps equal (the reference of the tests), and the learner's
        pass over stored slices: under autograd, gradients flow to the embeddings (and to
        the model's parameters where they train), for beliefs trained through the LM."""
        return self.family.sequence(self.hf_model, embeddings, self.kernel.layer, self.window)


class FrozenLanguageModel(LanguageModel):
    """A frozen LM run incrementally: one token per env per call.

    ``lm="minilm"`` (the embedded pre-trained MiniLM-L6, run causally), ``"tiny"`` /
    ``"tiny-gpt2"`` (random test configs) or a model directory on disk (BERT, RoBERTa or
    GPT-2 architectures, or a TransfoXL checkpoint such as ``transfo-xl-wt103``, the
    paper's LM). The model never trains: its parameters have ``requires_grad=False``, it
    stays in eval mode whatever :meth:`train` is called with, and the kernel runs under
    ``no_grad``.

    Args:
        lm: ``"minilm"``, ``"tiny"``, ``"tiny-gpt2"`` or a directory.
        window, keep, layer, in_keys, out_keys, env_index_key, is_init_key, start_cache,
            lm_dtype: see :class:`LanguageModel`.
        seed: initialisation seed of the tiny configs.
        model: a model of ``lm``'s architecture to run instead of ``lm``'s own weights
            (a randomly initialised one, for the random-LM controls); it is frozen here.
        device: where the weights, the per-env caches and the step run (``None``: the
            CPU; ``"cuda"``, ``"auto"``: see :func:`~elsllm_rl.device.resolve_device`).
            Inputs on another device are moved to it; the belief comes back on it.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> lm = FrozenLanguageModel("tiny", window=16)
        >>> td = TensorDict({"lm_input": torch.randn(3, lm.width)}, batch_size=[3])
        >>> lm(td)["belief"].shape
        torch.Size([3, 32])
    """

    def __init__(
        self,
        lm: str | os.PathLike = "minilm",
        window: int | None = None,
        keep: int | None = None,
        layer: int = -1,
        seed: int = 0,
        in_keys: list[NestedKey] | None = None,
        out_keys: list[NestedKey] | None = None,
        env_index_key: NestedKey = "env_index",
        is_init_key: NestedKey = "is_init",
        model: torch.nn.Module | None = None,
        start_cache: int = DEFAULT_START_CACHE,
        lm_dtype: str = "float32",
        device: str | torch.device | None = None,
    ):
        target = str(resolve_device(device))
        if model is None:
            hf_model = load_hf_model(str(lm), seed, target)
        else:
            hf_model = model.to(target).eval().requires_grad_(False)
        super().__init__(
            hf_model, shared=model is None, lm_name=str(lm), seed=seed, window=window, keep=keep, layer=layer,
            in_keys=in_keys, out_keys=out_keys, env_index_key=env_index_key, is_init_key=is_init_key,
            start_cache=start_cache, lm_dtype=lm_dtype,
        )
        self.train(False)

    def train(self, mode: bool = True) -> FrozenLanguageModel:
        # The LM is frozen: whatever is asked, it stays in eval mode (no dropout).
        super().train(mode)
        self.hf_model.eval()
        return self


class TrainableLanguageModel(LanguageModel):
    """An LM whose weights train (the TrainLLM ablation), run incrementally at collection.

    The learner trains ``model`` through :meth:`sequence`; call :meth:`refresh` after each
    update so that the incremental kernel steps with the new weights. Dropout should be off
    (:func:`~elsllm_rl.modules.lm.loading.build_random_lm` turns it off) so that the
    incremental pass and the batched pass compute the same function.

    Args:
        model: the trainable base model (its parameters keep their ``requires_grad``).
        lm: the name of its architecture's source (``"minilm"``, ``"tiny"``, a directory).
        window, keep, layer, seed: see :class:`LanguageModel`.

    Examples:
        >>> from elsllm_rl.modules.lm.loading import build_random_lm
        >>> lm = TrainableLanguageModel(build_random_lm("tiny").requires_grad_(True), "tiny", window=8)
        >>> any(p.requires_grad for p in lm.parameters())
        True
    """

    def __init__(self, model: torch.nn.Module, lm: str | os.PathLike, window: int | None = None,
                 keep: int | None = None, layer: int = -1, seed: int = 0):
        super().__init__(model, shared=False, lm_name=str(lm), seed=seed, window=window, keep=keep, layer=layer)

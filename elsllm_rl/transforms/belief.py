"""BeliefTransform: the frozen KEBSE belief written beside the observation."""
from __future__ import annotations

import os
from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictSequential
from tensordict.utils import NestedKey
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform
from torchrl.envs.transforms.utils import _get_reset

from elsllm_rl.modules.hopfield import _check_beta
from elsllm_rl.modules.jlp import JohnsonLindenstraussProjection
from elsllm_rl.modules.kebse import make_kebse
from elsllm_rl.modules.lm.caches import DEFAULT_START_CACHE
from elsllm_rl.modules.lm.language_model import FrozenLanguageModel
from elsllm_rl.modules.lm.loading import build_random_lm
from elsllm_rl.transforms.token import missing_key_error

__all__ = ["BeliefTransform"]


class BeliefTransform(Transform):
    """Writes the ELSLLM belief ``h_t = LM(e_0..e_t)`` at reset and at every step.

    Runs KEBSE (:func:`~elsllm_rl.modules.make_kebse`: JLP, Hopfield retrieval, frozen LM)
    on the env's ``token`` incrementally: each step appends one token per env to that env's
    LM cache; a reset of env ``i`` (full, or ``"_reset"``-masked in batched envs and
    collectors) empties env ``i``'s cache and nothing else. The whole env batch goes
    through the LM in one call, so appending the transform to a batched env (``num_envs >
    1``) is the fast arrangement; in a collector worker the LM is built once per worker.

    The frozen parts never train: ``P`` and ``E`` are buffers, the LM's parameters have
    ``requires_grad=False`` and it stays in eval mode whatever ``env.train()`` sets.

    Args:
        lm: ``"minilm"`` (the embedded pre-trained MiniLM, default), ``"tiny"``,
            ``"tiny-gpt2"`` or a Hugging Face model directory.
        beta: Hopfield inverse temperature (``>= 0``; ``float("inf")`` for the arg-max row).
        window: LM context bound in tokens; ``None`` (default): 128, or the LM's
            position limit if smaller. An explicit window beyond the limit is an error.
        in_keys: ``[token_key]``, default ``["token"]``.
        out_keys: ``[belief_key]``, default ``["belief"]``.
        token_dim: ``d_a + d_o``; read from the parent's spec when ``None``.
        **kebse_kwargs: the other options of :func:`~elsllm_rl.modules.make_kebse`
            (``keep``, ``layer``, ``jlp_scale``, ``similarity``, ``fold``, ``top_k``,
            ``chunk_size``, ``retrieval_cache``, ``seed``) and of the LM (``random_weights``:
            a seed, to run ``lm``'s architecture frozen with weights re-initialised by the
            model's own initialisation under that seed while the retrieval keeps ``lm``'s
            pre-trained vocabulary, the random-LM control; ``start_cache``, ``lm_dtype``,
            ``device``). ``retrieval_cache`` defaults to 16384 here: the retrieval of
            a token seen before is looked up, not recomputed; ``start_cache`` to 1024: the
            LM pass of an episode's first token seen before is looked up too, so a reset
            of a few envs rarely costs a pass over the LM's weights. ``device`` (default the
            CPU; ``"cuda"``, ``"auto"``) is where the projection, the retrieval and the LM
            run: the token goes there and the belief comes back to the env's device, so
            the envs keep stepping on the CPU.

    Examples:
        >>> from elsllm_rl import BeliefTransform, make_env
        >>> env = make_env("DoorKey-5x5", num_envs=2, obs_mode="symbolic")
        >>> env.append_transform(BeliefTransform(lm="tiny", beta=1.0, window=16))
        TransformedEnv(...)
        >>> env.rollout(3)["next", "belief"].shape
        torch.Size([2, 3, 32])
    """

    def __init__(
        self,
        lm: str | os.PathLike = "minilm",
        beta: float = 1.0,
        window: int | None = None,
        *,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
        token_dim: int | None = None,
        **kebse_kwargs,
    ):
        in_keys = ["token"] if in_keys is None else list(in_keys)
        out_keys = ["belief"] if out_keys is None else list(out_keys)
        if len(in_keys) != 1 or len(out_keys) != 1:
            raise ValueError(f"BeliefTransform takes one in_key and one out_key, got {in_keys}, {out_keys}")
        super().__init__(in_keys=in_keys, out_keys=out_keys)
        allowed = {"keep", "layer", "jlp_scale", "similarity", "fold", "top_k", "chunk_size", "retrieval_cache", "seed",
                   "start_cache", "lm_dtype", "device", "random_weights"}
        unknown = sorted(set(kebse_kwargs) - allowed)
        if unknown:
            raise TypeError(f"BeliefTransform got unknown option(s) {unknown}; accepted: {sorted(allowed)}")
        kebse_kwargs.setdefault("retrieval_cache", 16384)
        seed = kebse_kwargs.get("seed", 0)
        random_weights = kebse_kwargs.pop("random_weights", None)
        model = None
        if random_weights is not None:  # lm's architecture, re-initialised; the retrieval keeps lm's vocabulary
            pretrained = FrozenLanguageModel(lm, window=window, start_cache=0)
            kebse_kwargs["patterns"] = pretrained.input_embeddings
            model = build_random_lm(lm, seed=int(random_weights))
        # The LM is built now (it fixes the belief width); the projection once d_in is known.
        self.lm = FrozenLanguageModel(
            lm,
            window=window,
            keep=kebse_kwargs.pop("keep", None),
            layer=kebse_kwargs.pop("layer", -1),
            seed=seed,
            out_keys=["belief"],
            model=model,
            start_cache=kebse_kwargs.pop("start_cache", DEFAULT_START_CACHE),
            lm_dtype=kebse_kwargs.pop("lm_dtype", "float32"),
            device=kebse_kwargs.pop("device", None),
        )
        self.beta = _check_beta(beta)
        self._kebse_kwargs = kebse_kwargs
        self.kebse: TensorDictSequential | None = None
        self._belief: torch.Tensor | None = None
        if token_dim is not None:
            self._build(token_dim)

    @property
    def device(self) -> torch.device:
        """Where the KEBSE runs (the belief is returned on the env's device)."""
        return self.lm.device

    @property
    def belief_dim(self) -> int:
        return self.lm.width

    @property
    def projection(self) -> JohnsonLindenstraussProjection:
        """The JLP of the KEBSE (built once the token size is known)."""
        if self.kebse is None:
            raise RuntimeError("BeliefTransform: the projection is built once the token size is known")
        return next(m for m in self.kebse.modules() if isinstance(m, JohnsonLindenstraussProjection))

    def _build(self, token_dim: int) -> None:
        if self.kebse is not None:
            if self._token_dim != token_dim:
                raise ValueError(f"BeliefTransform was built for tokens of size {self._token_dim}, got {token_dim}")
            return
        self._token_dim = int(token_dim)
        self.kebse = make_kebse(
            self._token_dim, self.lm, self.beta, in_key="token", out_key="belief", **self._kebse_kwargs
        )

    def train(self, mode: bool = True) -> BeliefTransform:
        super().train(mode)
        self.lm.train(False)  # frozen: always eval
        return self

    # ------------------------------------------------------------------ run
    def _run(self, token: torch.Tensor, rows: torch.Tensor | None, is_init: torch.Tensor | None) -> torch.Tensor:
        if token.shape[-1] != self._token_dim:
            raise ValueError(f"BeliefTransform expects tokens of size {self._token_dim}, got {token.shape[-1]}")
        if not bool(torch.isfinite(token).all()):
            raise ValueError(
                f"BeliefTransform: the token {self.in_keys[0]!r} holds non-finite values (NaN or inf); "
                "they would make every later belief of the episode NaN"
            )
        n = token.shape[0]
        device = self.lm.device
        td = TensorDict({"token": token.to(device)}, batch_size=[n])
        if rows is not None:
            td.set("env_index", rows.to(device))
        if is_init is not None:
            td.set("is_init", is_init.to(device))
        return self.kebse(td).get("belief").to(token.device)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        batch_shape = tensordict_reset.batch_size
        token = self._token(tensordict_reset)
        if self.kebse is None:
            self._build(token.shape[-1])
        token = token.reshape(-1, token.shape[-1])
        n = token.shape[0]
        if tensordict is None or self._belief is None or self._belief.shape[0] != n or self.lm.kernel.batch_size != n:
            self.lm.allocate(n)
            self._belief = self._run(token, None, torch.ones(n, dtype=torch.bool))
        else:
            reset = _get_reset(self.parent.reset_keys[0], tensordict).reshape(-1)
            rows = reset.nonzero().squeeze(-1)
            if rows.numel():
                fresh = self._run(token[rows], rows, torch.ones(rows.numel(), dtype=torch.bool))
                self._belief = self._belief.index_copy(0, rows, fresh)
        tensordict_reset.set(self.out_keys[0], self._belief.reshape(*batch_shape, -1).clone())
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        batch_shape = next_tensordict.batch_size
        token = self._token(next_tensordict)
        self._belief = self._run(token.reshape(-1, token.shape[-1]), None, None)
        next_tensordict.set(self.out_keys[0], self._belief.reshape(*batch_shape, -1).clone())
        return next_tensordict

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError("BeliefTransform keeps per-env LM state: use it as an env transform")

    forward = _call

    def _missing_token(self, keys) -> KeyError:
        return missing_key_error(
            "BeliefTransform",
            "token",
            self.in_keys[0],
            keys,
            "in_keys=[<key>], or append ActionObservationToken() before it",
        )

    def _token(self, tensordict: TensorDictBase) -> torch.Tensor:
        token = tensordict.get(self.in_keys[0], None)
        if token is None:
            raise self._missing_token(tensordict.keys(True, True))
        return token

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        if self.in_keys[0] not in observation_spec.keys(True, True):
            raise self._missing_token(observation_spec.keys(True, True))
        token_spec = observation_spec[self.in_keys[0]]
        self._build(int(token_spec.shape[-1]))
        observation_spec[self.out_keys[0]] = Unbounded(
            shape=(*self.parent.batch_size, self.belief_dim), dtype=torch.float32, device=token_spec.device
        )
        return observation_spec

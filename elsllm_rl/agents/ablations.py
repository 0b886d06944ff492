"""The ablations of the paper's Figure 8, with the belief trained through the LM.

- ``elsllm_train_input``: JLP and MHN replaced by a learnable MLP into the LM's embedding
  space; the pre-trained LM stays frozen, gradients flow through it to the MLP.
- ``elsllm_train_llm``: the JLP kept, the MHN removed, the LM's architecture randomly
  initialised and trained from scratch.

The belief is computed by the policy at collection (incrementally, as ELSLLM's transform
does) and recomputed from the stored tokens over whole env sequences in the learner
(:class:`~elsllm_rl.modules.trainable_belief.TrainableBelief`), through the PPO loop's
learner hooks (:class:`TrainedBeliefHooks`).
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torch import nn
from torchrl.envs import EnvBase, InitTracker, Transform

from elsllm_rl.agents.actor_critic import ActorCritic, build_actor_critic
from elsllm_rl.agents.base import PPOHooks, one_process_only
from elsllm_rl.modules.jlp import JohnsonLindenstraussProjection
from elsllm_rl.modules.lm.language_model import FrozenLanguageModel, TrainableLanguageModel
from elsllm_rl.modules.lm.loading import TINY_CONFIGS, build_random_lm, resolve_lm
from elsllm_rl.modules.lm.transfo_xl import is_transfo_xl_dir
from elsllm_rl.modules.trainable_belief import TrainableBelief

__all__ = ["TrainedBeliefHooks", "build_train_input", "build_train_llm", "env_transforms", "validate"]


def env_transforms(cfg) -> list[Transform]:
    """``is_init`` marks episode starts for the policy's LM state."""
    return [InitTracker()]


class _JLPMap(nn.Module):
    """The frozen JLP as a plain token -> embedding map."""

    def __init__(self, jlp: JohnsonLindenstraussProjection):
        super().__init__()
        self.jlp = jlp

    def forward(self, x):
        return self.jlp.project(x)


#: the ablations' rule: the belief trains in the policy, updated once per batch in one process
_one_process = one_process_only("elsllm_train_input/elsllm_train_llm",
                                "trains its belief in the policy and updates once per batch in one process")


def validate(cfg: dict) -> None:
    """The ablations' rules: one process, and minibatches of whole env sequences (the
    trained belief is recomputed over each env's tokens in order)."""
    _one_process(cfg)
    if cfg["minibatch_cut"] != "sequences":
        raise ValueError("agent=elsllm_train_input/elsllm_train_llm recomputes its trained belief over whole env "
                         f"sequences: minibatch_cut must be sequences, got {cfg['minibatch_cut']!r}")


class TrainedBeliefHooks(PPOHooks):
    """The PPO loop's hooks for a belief computed and trained in the policy.

    At collection the policy runs the belief incrementally before the actor. In the
    learner, each epoch first recomputes every step's belief from the stored tokens
    without gradients (for GAE), and each minibatch of whole env sequences recomputes its
    beliefs with gradients into the trained part. The tokens of the last ``window - 1``
    steps of a batch are kept as the context of the next batch's first steps.

    Args:
        belief: the trainable belief (input map and LM).
    """

    sequence_minibatches = True

    def __init__(self, belief: TrainableBelief):
        self.belief = belief
        self.prefix: torch.Tensor | None = None  # the tokens preceding the batch
        self._with_belief: dict[int, TensorDictSequential] = {}

    def _prepend(self, module: TensorDictModuleBase) -> TensorDictSequential:
        """``belief -> module``, built once per module."""
        if id(module) not in self._with_belief:
            self._with_belief[id(module)] = TensorDictSequential(self.belief, module)
        return self._with_belief[id(module)]

    def collect_policy(self, actor: TensorDictModuleBase) -> TensorDictModuleBase:
        return self._prepend(actor)

    def value_policy(self, operator: TensorDictModuleBase) -> TensorDictModuleBase:
        return self._prepend(operator)

    def beliefs(self, data: TensorDictBase, prefix: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        """Beliefs of the batch's steps and of their next observations, from the stored
        tokens (with gradients when enabled).

        The next observation of the batch's last step continues its episode, so it is
        appended to the sequence; inside the batch the next belief of a step is the
        following step's, except after an episode end, where the final observation's belief
        is approximated by the last step's (it only matters for the value bootstrap of
        time-outs).
        """
        tokens = torch.cat([data["token"], data["next", "token"][:, -1:]], 1)
        steps = torch.cat([data["episode_length"][..., 0], data["next", "episode_length"][:, -1:, 0]], 1)
        beliefs = self.belief.sequence_belief(tokens, steps, prefix)
        root = beliefs[:, :-1]
        following = beliefs[:, 1:]
        done = data["next", "done"][..., 0].clone()
        done[:, -1] = False
        nxt = torch.where(done.unsqueeze(-1), root, following)
        return root, nxt

    def before_epoch(self, data: TensorDictBase) -> None:
        with torch.no_grad():
            root, nxt = self.beliefs(data, self.prefix)
        data.set("belief", root)
        data.set(("next", "belief"), nxt)

    def before_minibatch(self, batch: TensorDictBase, index: torch.Tensor | None) -> TensorDictBase:
        batch = batch.clone(False)
        root, _ = self.beliefs(batch, None if self.prefix is None else self.prefix[index])
        batch.set("belief", root)  # with gradients into the trained belief
        return batch

    def after_update(self, data: TensorDictBase) -> None:
        self.belief.refresh()
        keep = self.belief.window - 1
        seq = data["token"] if self.prefix is None else torch.cat([self.prefix, data["token"]], 1)
        self.prefix = seq[:, -keep:].clone()

    def parameters(self) -> list[torch.nn.Parameter]:
        return [p for p in self.belief.parameters() if p.requires_grad]

    def state_dict(self) -> dict:
        return self.belief.trainable_state_dict()

    def load_state_dict(self, state: dict | None) -> None:
        self.belief.load_state_dict(state or {}, strict=False)
        self.belief.refresh()

    def to(self, device: torch.device | str) -> None:
        self.belief.to(device)


def _finish(env: EnvBase, cfg, belief: TrainableBelief) -> ActorCritic:
    return build_actor_critic(env, belief_key="belief", belief_dim=belief.lm.width, features=cfg.features,
                              encoder_kind=cfg.encoder, heads=cfg.heads, hooks=TrainedBeliefHooks(belief))


def _check_recomputable(lm: str) -> None:
    """The learner recomputes beliefs over window segments (see ``recompute_over_slices``);
    TransfoXL's memory recursion reaches ``n_layer * mem_len`` tokens back instead."""
    name = resolve_lm(lm)
    if name not in TINY_CONFIGS and is_transfo_xl_dir(name):
        raise ValueError(
            f"the TrainInput and TrainLLM ablations do not support a TransfoXL LM ({name!r}): their learner "
            "recomputes each belief from the window of tokens before it, while TransfoXL's memory reaches "
            "n_layer x mem_len tokens back; use lm=minilm or a BERT, RoBERTa or GPT-2 directory"
        )


def build_train_input(env: EnvBase, cfg) -> ActorCritic:
    _check_recomputable(cfg.lm)
    lm = FrozenLanguageModel(cfg.lm, window=cfg.window, seed=cfg.kebse_seed)
    d_in = int(env.observation_spec["token"].shape[-1])
    mlp = nn.Sequential(nn.Linear(d_in, cfg.train_input_hidden), nn.ReLU(), nn.Linear(cfg.train_input_hidden, lm.width))
    return _finish(env, cfg, TrainableBelief(mlp, lm))


def build_train_llm(env: EnvBase, cfg) -> ActorCritic:
    _check_recomputable(cfg.lm)
    model = build_random_lm(cfg.lm, seed=cfg.kebse_seed)
    model.requires_grad_(True)
    lm = TrainableLanguageModel(model, cfg.lm, window=cfg.window, seed=cfg.kebse_seed)
    d_in = int(env.observation_spec["token"].shape[-1])
    jlp = JohnsonLindenstraussProjection(d_in, lm.width, scale=cfg.jlp_scale, seed=cfg.kebse_seed)
    return _finish(env, cfg, TrainableBelief(_JLPMap(jlp), lm))

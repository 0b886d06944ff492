"""The agents ``recipes/train.py`` can train, by name."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from elsllm_rl.agents import ablations, dtqn, elsllm, helm, lstm_ppo, ppo

__all__ = ["AGENTS", "AgentSpec", "get_agent"]


@dataclass(frozen=True)
class AgentSpec:
    """An agent: the env transforms it needs, the network it trains and its training loop.

    Attributes:
        name: the name ``recipes/train.py agent=`` takes.
        env_transforms: ``cfg -> list of transforms`` appended to the env.
        build: ``(env, cfg) -> network``.
        description: one line for listings.
        loop: ``"ppo"`` (the PPO loop) or ``"dqn"`` (DTQN's Q-learning loop); see
            :data:`elsllm_rl.training.dispatch.LOOPS`.
        uses_lm: whether the agent loads the ``lm`` of its config.
    """

    name: str
    env_transforms: Callable
    build: Callable
    description: str
    loop: str = "ppo"
    uses_lm: bool = False


AGENTS: dict[str, AgentSpec] = {
    "elsllm": AgentSpec(
        "elsllm", elsllm.env_transforms, elsllm.build, "CNN + frozen LM belief of (a_{t-1}, o_t) tokens", uses_lm=True,
    ),
    "ppo": AgentSpec("ppo", ppo.env_transforms, ppo.build, "CNN, no memory"),
    "lstm_ppo": AgentSpec("lstm_ppo", lstm_ppo.env_transforms, lstm_ppo.build, "CNN + LSTM trained over sequences"),
    "helm": AgentSpec(
        "helm", helm.env_transforms, helm.build, "CNN + frozen LM belief of o_t tokens, cosine retrieval", uses_lm=True,
    ),
    "elsllm_train_input": AgentSpec(
        "elsllm_train_input", ablations.env_transforms, ablations.build_train_input,
        "ablation: a learnable MLP into the frozen LM (no JLP, no MHN)", uses_lm=True,
    ),
    "elsllm_train_llm": AgentSpec(
        "elsllm_train_llm", ablations.env_transforms, ablations.build_train_llm,
        "ablation: JLP into a randomly initialised LM trained from scratch (no MHN)", uses_lm=True,
    ),
    "dtqn": AgentSpec(
        "dtqn", dtqn.env_transforms, dtqn.build, "transformer over the last K observations, Q-learning", loop="dqn",
    ),
}


def get_agent(name: str) -> AgentSpec:
    if name not in AGENTS:
        raise ValueError(f"unknown agent {name!r}; accepted: {', '.join(AGENTS)}")
    return AGENTS[name]

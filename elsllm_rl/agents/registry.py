"""The agents ``agent=`` can name, by name."""
from __future__ import annotations

from elsllm_rl.agents import ablations, controls, dtqn, elsllm, helm, lstm_ppo, ppo
from elsllm_rl.agents.base import Agent

__all__ = ["AGENTS", "get_agent"]

AGENTS: dict[str, Agent] = {
    agent.name: agent
    for agent in (
        Agent("elsllm", elsllm.env_transforms, elsllm.build, "CNN + frozen LM belief of (a_{t-1}, o_t) tokens",
              uses_lm=True),
        Agent("ppo", ppo.env_transforms, ppo.build, "CNN, no memory"),
        Agent("lstm_ppo", lstm_ppo.env_transforms, lstm_ppo.build, "CNN + LSTM trained over sequences",
              validate=lstm_ppo.validate),
        Agent("helm", helm.env_transforms, helm.build, "CNN + frozen LM belief of o_t tokens, cosine retrieval",
              uses_lm=True),
        Agent("elsllm_train_input", ablations.env_transforms, ablations.build_train_input,
              "ablation: a learnable MLP into the frozen LM (no JLP, no MHN)", uses_lm=True,
              validate=ablations.validate),
        Agent("elsllm_train_llm", ablations.env_transforms, ablations.build_train_llm,
              "ablation: JLP into a randomly initialised LM trained from scratch (no MHN)", uses_lm=True,
              validate=ablations.validate),
        Agent("elsllm_random_lm", controls.random_lm_transforms, controls.build,
              "control: ELSLLM with the frozen LM's weights re-initialised (the same retrieval)", uses_lm=True),
        Agent("elsllm_zero_belief", controls.zero_belief_transforms, controls.build,
              "control: ELSLLM's network with a belief of zeros (no memory)", uses_lm=True),
        Agent("dtqn", dtqn.env_transforms, dtqn.build, "transformer over the last K observations, Q-learning",
              loop="dqn", validate=dtqn.validate),
    )
}


def get_agent(name: str) -> Agent:
    """The registered agent ``name``.

    Raises:
        ValueError: an unknown name, with the accepted ones.

    Examples:
        >>> get_agent("dtqn").loop, get_agent("elsllm").uses_lm
        ('dqn', True)
    """
    if name not in AGENTS:
        raise ValueError(f"unknown agent {name!r}; accepted: {', '.join(AGENTS)}")
    return AGENTS[name]

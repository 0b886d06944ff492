# The tuning sweep's choice per agent and task family (written by recipes/study.py sweep
# report --apply; a run takes its agent's entry for its env's family with settings=tuned).
# Sweep: docs/results/sweep (MiniGrid: DoorKey-5x5 and Unlock, symbolic view).
# An agent entry `same_as: <agent>` takes that agent's entries (ELSLLM's ablations take
# ELSLLM's); a family entry `same_as: <family>` takes that family's choice: the sweep ran on
# MiniGrid only, so RandomMaze and Procgen runs take the MiniGrid choice, untuned there.
ppo:
  minigrid:
    configuration: common_lr7e-4
    settings:
      rollout_len: 128
      epochs: 4
      minibatches: 8
      lr: 0.0007
      gae_lambda: 0.95
      ent_coef: 0.01
  random_maze: {same_as: minigrid}
  procgen: {same_as: minigrid}
elsllm:
  minigrid:
    configuration: common_lr7e-4
    settings:
      rollout_len: 128
      epochs: 4
      minibatches: 8
      lr: 0.0007
      gae_lambda: 0.95
      ent_coef: 0.01
  random_maze: {same_as: minigrid}
  procgen: {same_as: minigrid}
helm:
  minigrid:
    configuration: common_lr7e-4
    settings:
      rollout_len: 128
      epochs: 4
      minibatches: 8
      lr: 0.0007
      gae_lambda: 0.95
      ent_coef: 0.01
  random_maze: {same_as: minigrid}
  procgen: {same_as: minigrid}
lstm_ppo:
  minigrid:
    configuration: common_32envs
    settings:
      rollout_len: 64
      epochs: 4
      minibatches: 8
      lr: 0.00025
      gae_lambda: 0.95
      ent_coef: 0.01
      num_envs: 32
  random_maze: {same_as: minigrid}
  procgen: {same_as: minigrid}
dtqn:
  minigrid:
    configuration: eps_fraction0.3
    settings:
      dtqn_updates_per_step: 0.0625
      dtqn_prefill: 5000
      dtqn_eps_fraction: 0.3
      dtqn_eps_schedule: linear  # what the sweep ran (before the reference's schedule was the default)
      dtqn_network: prenorm      # and its network
  random_maze: {same_as: minigrid}
  procgen: {same_as: minigrid}
# Not swept: ELSLLM's two ablations (Figure 8) take ELSLLM's choice, so that they differ from
# it only in the memory path that each ablates.
elsllm_train_input:
  same_as: elsllm
elsllm_train_llm:
  same_as: elsllm
# Not swept either: the controls of "what pre-training buys" take ELSLLM's choice, so that each
# differs from it in one thing (the LM's weights; the belief itself).
elsllm_random_lm:
  same_as: elsllm
elsllm_zero_belief:
  same_as: elsllm

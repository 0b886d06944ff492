ppo:
  configuration: common_lr7e-4
  settings:
    rollout_len: 128
    epochs: 4
    minibatches: 8
    lr: 0.0007
    gae_lambda: 0.95
    ent_coef: 0.01
elsllm:
  configuration: common_lr7e-4
  settings:
    rollout_len: 128
    epochs: 4
    minibatches: 8
    lr: 0.0007
    gae_lambda: 0.95
    ent_coef: 0.01
helm:
  configuration: common_lr7e-4
  settings:
    rollout_len: 128
    epochs: 4
    minibatches: 8
    lr: 0.0007
    gae_lambda: 0.95
    ent_coef: 0.01

ncbf_gym/ACC-v0:
  algo: ppo
  n_timesteps: 150000
  policy: MlpPolicy
  n_envs: 4
  seed: 0
  filter: ncbf
  env_kwargs:
    lead: random
  obs_scale:
  - 30.0
  - 100.0
  - 30.0
  eval_episodes: 20
  eval_leads:
  - constant
  - random
  n_steps: 512
  batch_size: 128
  n_epochs: 10
  learning_rate: 0.0003
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs:
    net_arch:
    - 64
    - 64
    log_std_init: -0.5

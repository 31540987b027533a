# The README's main job (`covermarl demo`, `covermarl train --config configs/default.yaml`):
# MAPPO on the paper's 10x10 setting with the 9x9 window (the env and algo sections of
# configs/paper/mappo_etr_10x10_w9.yaml: 3 agents, 15 static + 2 dynamic obstacles, 90-step
# episodes, ETR observations, the step-cost reward term), trained for 2 minutes of the
# process's CPU time (one torch thread: about 2 wall minutes where it has a core to itself;
# the lr and entropy schedules follow that budget, `max_minutes` caps the wait on a busy
# machine), then evaluated on the paper configs' 100 held-out maps of eval seed 1.
# The MADDPG demo it replaced: configs/tiny_maddpg.yaml.
env:
  height: 10
  width: 10
  n_static_obstacles: 15
  map_generator: random
  n_agents: 3
  n_dynamic_obstacles: 2
  max_steps: 90
  observation: etr
  window: 9
  # the learner also pays 10 per agent-step until the episode ends (a makespan cost): with the
  # paper's reward alone greedy play parks; 10 beat 3 on 10x10 (docs/ppo.md, "Step cost 10")
  extra_rewards: [step_cost]
  extra_reward_coefs: [10.0]
algo:
  name: mappo
  num_envs: 128
  rollout_length: 64
  total_env_steps: 3000000  # the schedule's length; the CPU budget ends the run long before
  epochs: 4
  minibatches: 16
  lr: 0.0005
  gamma: 0.99
  gae_lambda: 0.95
  ent_coef: 0.01
  ent_coef_final: 0.0
  hidden: 256
  critic_hidden: 256
train:
  seed: 0
  torch_threads: 1
  max_cpu_minutes: 2
  max_minutes: 10
  eval_every: 900  # training episodes (about 10 rollouts)
  eval_seed: 7  # progress checks' odd stream, not the final eval's
  eval_episodes: 50
eval:
  episodes: 100
  seed: 1

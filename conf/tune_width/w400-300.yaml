# @package _global_
# The tuning study's second width for the MLP agents: Stable-Baselines3's TD3 default, two layers of 400 and 300.
agent:
  hidden: [400, 300]

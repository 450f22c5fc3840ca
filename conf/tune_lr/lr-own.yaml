# @package _global_
# The tuning study's fourth learning-rate setting: the actor/critic pair of the agent's own yaml.

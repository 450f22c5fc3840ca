# @package _global_
# The tuning study's width setting: the hidden layers of the agent's own yaml.

# Double gyre with fixed A = 0.1, omega = 2 pi / 10; start and target drawn per episode.
defaults:
  - schema_gyre   # the gyre system's typed keys (hyperrl/training/config_schema.py)
  - _self_
name: gyre
system: gyre
A_range: [0.1, 0.1]
omega_range: [0.6283185307179586, 0.6283185307179586]
eps: 0.25
max_steps: 800
alpha: 0.1

# Double gyre with A ~ U(0.1, 0.4) and omega ~ U(2 pi / 10, 2 pi / 2).
defaults:
  - schema_gyre   # the gyre system's typed keys (hyperrl/training/config_schema.py)
  - _self_
name: gyre_param
system: gyre
A_range: [0.1, 0.4]
omega_range: [0.6283185307179586, 3.141592653589793]
eps: 0.25
max_steps: 800
alpha: 0.1

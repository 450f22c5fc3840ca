# Kuramoto–Sivashinsky, fixed nu = 0; the reference y_ref is drawn per episode.
defaults:
  - schema_ks   # the ks system's typed keys (hyperrl/training/config_schema.py)
  - _self_
name: ks
system: ks
nu_range: [0.0, 0.0]
y_ref_range: [-3.0, 3.0]
n_sensors: 8
burn_in: 100.0
max_steps: 1000
frame_skip: 2
alpha: 0.1

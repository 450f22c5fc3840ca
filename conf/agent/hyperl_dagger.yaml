# HypeRL-DAgger: hyperl's hypernetwork actor of z = [observation, params] (main net hidden 256), learned by
# imitation of the system's MPC as conf/agent/dagger.yaml.
name: hyperl_dagger
algorithm: dagger
arch: hyper
use_params: true
hidden: [256]
embedding: [256, 512, 1024]
blocks_per_stage: 2
loss_function: l2
actor_lr: 1.0e-3
beta_decay: 0.5
teacher_horizon: null
teacher_iterations: null
teacher_replan_every: null

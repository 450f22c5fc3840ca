# DAgger (Ross, Gordon & Bagnell 2011) of the system's MPC (hyperrl/agents/dagger.py,
# hyperrl/training/imitation_loop.py): td3's deterministic tanh MLP actor of [observation, params], regressed
# (MSE in action space, Adam) on the MPC teacher's first action at every state the mixture policy visits.
# Iteration i acts with the teacher at rate beta_decay^(i-1): the first iteration is the teacher's; 0: only the
# first, then the learner's alone (Ross et al.'s two schedules).
# The teacher is hyperrl.control's planner with the system's MPC settings, re-planned at every step;
# teacher_horizon / teacher_iterations: a cheaper teacher (null: the system's MPC horizon and iterations).
name: dagger
algorithm: dagger
arch: mlp
use_params: true
hidden: [256, 256]
loss_function: l2
actor_lr: 1.0e-3
beta_decay: 0.5
teacher_horizon: null
teacher_iterations: null

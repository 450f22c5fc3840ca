# DAgger (Ross, Gordon & Bagnell 2011) of the system's MPC (hyperrl/agents/dagger.py,
# hyperrl/training/imitation_loop.py): td3's deterministic tanh MLP actor of [observation, params], regressed
# (MSE in action space, Adam) on the MPC teacher's first action at every state the mixture policy visits.
# Iteration i acts with the teacher at rate beta_decay^(i-1): the first iteration is the teacher's; 0: only the
# first, then the learner's alone (Ross et al.'s two schedules).
# The teacher is hyperrl.control's MPC with the system's settings: it plans every replan_every steps and
# follows its plan in between, so a label is the MPC's own action at that state. teacher_horizon /
# teacher_iterations / teacher_replan_every: another teacher (null: the system's MPC settings; 1: plan at every state).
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
teacher_replan_every: null

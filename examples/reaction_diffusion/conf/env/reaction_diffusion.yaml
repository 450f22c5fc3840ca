# Linear reaction-advection-diffusion, y_t = D y_xx - c y_x + lam y + sum_i a_i psi_i(x), periodic;
# mu = (lam, c) ~ U(0.2, 0.6) x U(0, 1). Needs this example's folder on PYTHONPATH (README.md).
# No schema in a defaults list: the library checks these keys against the class's constructor.
name: reaction_diffusion
system: reaction_diffusion.ReactionDiffusionEnv
lam_range: [0.2, 0.6]
c_range: [0.0, 1.0]
diffusion: 0.1
n_points: 16
n_actuators: 4
actuator_width: 0.5
actuator_gain: 3.0
dt: 0.1
max_steps: 50
alpha: 1.0
init_amplitude: 0.2

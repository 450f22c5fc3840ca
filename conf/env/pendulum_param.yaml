# gymnasium's Pendulum-v1 with its mass m and length l ~ U(0.5, 2) (0.5 to 2 times their defaults of 1),
# drawn per episode. system: gym builds any gymnasium env (hyperrl/envs/gym_param.py); no schema in a
# defaults list: the library checks these keys against GymParamEnv's constructor.
name: pendulum_param
system: gym
env_id: Pendulum-v1
parameters:
  m: {range: [0.5, 2.0], attribute: m}   # the attribute env.unwrapped.m, set before each reset
  l: {range: [0.5, 2.0], attribute: l}
max_steps: 200

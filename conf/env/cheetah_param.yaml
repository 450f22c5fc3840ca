# gymnasium's HalfCheetah-v5 (MuJoCo: pip install -e '.[mujoco]') with its torso mass scaled by U(0.5, 2)
# and the sliding friction of every geom (so of the feet on the ground) by U(0.5, 1.5), drawn per episode.
name: cheetah_param
system: gym
env_id: HalfCheetah-v5
parameters:
  torso_mass: {range: [0.5, 2.0], scale: "model.body_mass[torso]"}
  friction: {range: [0.5, 1.5], scale: "model.geom_friction[*][0]"}
max_steps: 1000

# gymnasium's Hopper-v5 (MuJoCo: pip install -e '.[mujoco]') with its torso mass scaled by U(0.5, 2) and its
# foot's sliding friction by U(0.5, 1.5), drawn per episode. MuJoCo takes the larger friction of the two geoms
# in contact: the foot's 2.0 scaled to 1.0-3.0 stays at or above the floor's 1.0, so the whole range acts (the
# floor's friction would not: its 1.0 scaled to 0.5-1.5 never exceeds the foot's 2.0). Episodes end early when
# the hopper falls (gymnasium's healthy range), as on plain Hopper-v5.
name: hopper_param
system: gym
env_id: Hopper-v5
parameters:
  torso_mass: {range: [0.5, 2.0], scale: "model.body_mass[torso]"}
  foot_friction: {range: [0.5, 1.5], scale: "model.geom_friction[foot_geom][0]"}
max_steps: 1000

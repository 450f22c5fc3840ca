# @package _global_
# The gymnasium study's HalfCheetah part at 1 update per frame, the TD3 paper's and SB3's ratio: everything as in
# gym_cheetah.yaml but 1,000 updates per 1,000-step episode (4 times the 0.25 rows'), in its own folder.
#   python train.py +study=gym_cheetah_1upf -m                 (docs/results/cpu-quick/gym/run.sh train-1upf)
# A td3 run takes about 30 minutes on one core of a 2-core AMD EPYC, a hypernetwork run about 4 hours.
defaults:
  - gym_cheetah
  - _self_

protocol:
  updates_per_episode: 1000

hydra:
  sweep:
    dir: docs/results/cpu-quick/gym/runs-1upf

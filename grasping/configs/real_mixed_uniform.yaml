# Contact-GraspNet cpu_small: the clear-score run (real_mixed_clear) forked at its step 11700 with a plain ADD-S
# (loss.add_s_weighting uniform): under the clear score target the positives score low (sigmoid 0.13 at the
# median), so the paper's score-weighted ADD-S gives the pose heads a tenth of its weight, and the direction
# cosine term, whose target changes side from point to point, gives them 17-25x its gradient (issue 20). Here
# every positive point's distance to its nearest label grasp counts alike. Everything else is the clear run's:
# the same data, the direction term at 1, and its learning rate from step 11700 on (3.65e-5 decaying to 1e-5
# over its remaining 48300 iterations), so that the fork and the clear run compare at equal steps.
name: real_mixed_uniform
seed: 8
device: auto
threads: 1
init: models/contact_graspnet/runs/real_mixed_clear/checkpoint_0011700.pt
model:
  preset: cpu_small
data:
  train: [.cache/grasping/datasets/train_mixed, .cache/grasping/datasets/train_mixed_b]
  val: .cache/grasping/datasets/heldout_mixed
  val_views: 16
optim:
  batch_size: 1
  iterations: 48300
  lr: 0.0000365
  lr_final: 0.00001
  decay_start: 0.0
  grad_clip: 10.0
loss:
  score: 1.0
  add_s: 10.0
  width: 1.0
  direction: 1.0
  add_s_weighting: uniform
  top_k: 256
  score_target: clear
  grasp_tolerance: 0.02
log_every: 10
val_every: 500
checkpoint_every: 100
keep_every: 10000
out: models/contact_graspnet/runs/real_mixed_uniform

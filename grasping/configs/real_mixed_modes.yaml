# Contact-GraspNet cpu_small: the clear-score run (real_mixed_clear) forked at its step 11700 with a mode-seeking
# direction term (loss.direction_radius 0.01, grasping.contact_graspnet.losses.direction_loss): the approach
# target of a positive point is the approach, among the label grasps of the positive points within 1 cm, nearest
# the predicted one. At step 11700 the predicted approach at positive points of the held-out views misses its own
# label's by 32 deg (median) and the nearest label's within 1 cm by 22 deg, while those labels spread 20 deg
# (issue 20): points beside each other inherit grasps from different sides, and the mean of two sides is no
# grasp. Everything else is the clear run's: the same data, and its learning rate from step 11700 on (3.65e-5
# decaying to 1e-5 over its remaining 48300 iterations), so that the fork and the clear run compare at equal steps.
name: real_mixed_modes
seed: 6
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
  direction_radius: 0.01
  top_k: 256
  score_target: clear
  grasp_tolerance: 0.02
log_every: 10
val_every: 500
checkpoint_every: 100
keep_every: 10000
out: models/contact_graspnet/runs/real_mixed_modes

# Contact-GraspNet cpu_small: the clear-score run (real_mixed_clear) forked at its step 11700 with 8x its learning
# rate (3e-4 decaying to 3e-5 over the remaining 48300 iterations, the paper-target run's range): the pose heads
# underfit even the training views (issue 20: 24 % of its grasps at positive points within 2 cm of a label grasp
# on training views, 30 % on held-out ones), and fitting a few fixed views goes faster at a higher rate.
# Everything else is the clear run's, so that the fork and the clear run compare at equal steps.
# checkpoint_0007000.pt is kept from the first session's paired comparison (keep_every was 1000 then).
name: real_mixed_lr
seed: 5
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
  lr: 0.0003
  lr_final: 0.00003
  decay_start: 0.0
  grad_clip: 10.0
loss:
  score: 1.0
  add_s: 10.0
  width: 1.0
  direction: 1.0
  top_k: 256
  score_target: clear
  grasp_tolerance: 0.02
log_every: 10
val_every: 500
checkpoint_every: 100
keep_every: 10000
out: models/contact_graspnet/runs/real_mixed_lr

# Contact-GraspNet cpu_small: the clear-score run (real_mixed_clear) forked at its step 11700 with the direction
# term at a tenth of its weight (loss.direction 0.1; the paper has none): at step 11700 the direction cosine term
# gives 17x (baseline head) and 25x (approach head) the gradient norm the score-weighted ADD-S gives those heads,
# and 4.3 against 0.25 on the backbone (16 training views), while its target, the approach of each point's own
# label grasp, changes side from point to point (labels within 1 cm spread 20 deg): training follows a target
# with a floor of its own (direction term flat at 0.37-0.41 over 20000 steps) and the pose terms stay where they
# are (issue 20). Everything else is the clear run's: the same data, and its learning rate from step 11700 on
# (3.65e-5 decaying to 1e-5 over its remaining 48300 iterations), so that the fork and the clear run compare at
# equal steps.
name: real_mixed_adds
seed: 7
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
  direction: 0.1
  top_k: 256
  score_target: clear
  grasp_tolerance: 0.02
log_every: 10
val_every: 500
checkpoint_every: 100
keep_every: 10000
out: models/contact_graspnet/runs/real_mixed_adds

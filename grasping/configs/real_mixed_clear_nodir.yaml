# A/B branch of real_mixed_clear (issue 20): the same run, forked from its checkpoint and optimiser state at one
# step, with the direction loss off (the paper's weight 0). At positive points of the held-out validation views only
# about a third of the network's own grasps lie within 2 cm ADD-S of any label grasp and their approach is a median
# 37 deg from the label grasp of the same point; the direction term pulls each point towards the one label grasp it
# inherited from its nearest annotated contact, of the many valid ones there, and may average them. Compared with
# real_mixed_clear at equal steps on the same validation views (python -m grasping.train --evaluate).
name: real_mixed_clear_nodir
seed: 3
device: auto
threads: 1
init: models/contact_graspnet/runs/real_mixed_grasp/checkpoint_0030000.pt
model:
  preset: cpu_small
data:
  train: [.cache/grasping/datasets/train_mixed, .cache/grasping/datasets/train_mixed_b]
  val: .cache/grasping/datasets/heldout_mixed
  val_views: 16
optim:
  batch_size: 1
  iterations: 60000
  lr: 0.00005
  lr_final: 0.00001
  decay_start: 0.0
  grad_clip: 10.0
loss:
  score: 1.0
  add_s: 10.0
  width: 1.0
  direction: 0.0
  top_k: 256
  score_target: clear
  grasp_tolerance: 0.02
log_every: 10
val_every: 500
checkpoint_every: 100
keep_every: 10000
out: models/contact_graspnet/runs/real_mixed_clear_nodir

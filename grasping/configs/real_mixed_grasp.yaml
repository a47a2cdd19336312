# Contact-GraspNet cpu_small, the real_mixed run forked at step 29900 with the grasp-quality score target
# (issue 20; grasping.contact_graspnet.losses): a point's score is trained to say whether the grasp the network
# predicts there is good (within 2 cm ADD-S of a label grasp and opening to its width), not only whether some
# grasp exists there. 2 cm was chosen on 40 training views: 39 % of the predicted grasps at positive points lie
# within it, 55 % of those are analytically good in their scene against 17 % of the rest.
# Same data, seed and schedule as its control fork (score_target: contact).
name: real_mixed_grasp
seed: 2
device: auto
threads: 1
init: models/contact_graspnet/runs/real_mixed/checkpoint_0029900.pt
model:
  preset: cpu_small
data:
  train: .cache/grasping/datasets/train_mixed
  val: .cache/grasping/datasets/heldout_mixed
  val_views: 16
optim:
  batch_size: 1
  iterations: 30000
  lr: 0.0001
  lr_final: 0.00002
  decay_start: 0.0
  grad_clip: 10.0
loss:
  score: 1.0
  add_s: 10.0
  width: 1.0
  direction: 1.0
  top_k: 256
  score_target: grasp
  grasp_tolerance: 0.02
log_every: 10
val_every: 500
checkpoint_every: 100
keep_every: 10000
out: models/contact_graspnet/runs/real_mixed_grasp

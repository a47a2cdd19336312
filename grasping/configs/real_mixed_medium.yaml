# Contact-GraspNet at the paper's MLP widths (cpu_medium, 2.3 M parameters, 4x cpu_small's) trained from scratch on
# the mixed layout towards real tables (issue 20, items 4-5): five changes of cpu_small's loss from the same start
# left its pose heads where they were, so the width is the lever left to try besides compute. The scenes of the
# clear run (train objects 0..1199, and 0..2399 with the robosuite meshes), the paper's score target (the `clear`
# target needs a network whose poses already lie near labels), cpu_small's schedule shape stretched over 100000
# steps on one torch thread (the other core generates scenes). A run that accumulates over many sessions: its
# folder is committed and `make train-real TRAIN_REAL_CONFIG=grasping/configs/real_mixed_medium.yaml` resumes it
# on a fresh clone after regenerating the data.
name: real_mixed_medium
seed: 4
device: auto
threads: 1
model:
  preset: cpu_medium
data:
  train: [.cache/grasping/datasets/train_mixed, .cache/grasping/datasets/train_mixed_b]
  val: .cache/grasping/datasets/heldout_mixed
  val_views: 16
optim:
  batch_size: 1
  iterations: 100000
  lr: 0.001
  lr_final: 0.00001
  decay_start: 0.05
  grad_clip: 10.0
loss:
  score: 1.0
  add_s: 10.0
  width: 1.0
  direction: 1.0
  top_k: 256
log_every: 10
val_every: 500
checkpoint_every: 100
keep_every: 10000
out: models/contact_graspnet/runs/real_mixed_medium

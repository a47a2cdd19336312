# The control of real_mixed_medium: the same data, loss, seed and schedule (100000 steps, one thread) with the
# shipped network's width (cpu_small) from scratch, so that the two compare at equal steps: is the medium run
# slow because of its width, or is learning from scratch on the mixed data slow at any width?
name: real_mixed_small_scratch
seed: 4
device: auto
threads: 1
model:
  preset: cpu_small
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
out: models/contact_graspnet/runs/real_mixed_small_scratch

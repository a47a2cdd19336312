# The paper's configuration (Sundermeyer et al. 2021, Sec. IV-D): 20000 points, 2048 contact candidates,
# batch 3, Adam 1e-3 decaying to 1e-4, 144k iterations (~40 h on a V100). For a machine with a GPU.
# Same data commands as cpu_small.yaml (use more scenes: --count 10000).
name: paper
seed: 0
device: auto
threads: 0
model:
  preset: paper
data:
  train: .cache/grasping/datasets/train
  val: .cache/grasping/datasets/heldout
  val_views: 32
optim:
  batch_size: 3
  iterations: 144000
  lr: 0.001
  lr_final: 0.0001
  decay_start: 0.1
  grad_clip: 10.0
loss:
  score: 1.0
  add_s: 10.0
  width: 1.0
  direction: 0.0
  top_k: 512
log_every: 50
val_every: 2000
checkpoint_every: 1000
keep_every: 20000
out: .cache/grasping/runs/paper

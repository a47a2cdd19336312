# Smoke-test configuration: a tiny network on a handful of scenes (tests/grasping/test_train_smoke.py).
name: tiny
seed: 0
device: cpu
threads: 1
model:
  preset: tiny
data:
  train: .cache/grasping/datasets/tiny
optim:
  batch_size: 1
  iterations: 30
  lr: 0.003
  lr_final: 0.001
loss:
  top_k: 128
log_every: 5
checkpoint_every: 10
keep_every: 0
out: .cache/grasping/runs/tiny

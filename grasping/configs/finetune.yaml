# Fine-tune the shipped network (models/contact_graspnet) on another dataset, e.g. scenes of your own
# objects (python -m grasping.data.generate import-meshes ..., then annotate/scenes with --meshes):
#   python -m grasping.train --config grasping/configs/finetune.yaml --train-data DIR [--iterations N]
# Same network as cpu_small (init must hold the same config; loading is strict), lower learning rate.
name: finetune
seed: 1
device: auto
threads: 1
init: models/contact_graspnet/contact_graspnet.pt
model:
  preset: cpu_small
data:
  train: .cache/grasping/datasets/train   # or --train-data DIR
  val: .cache/grasping/datasets/heldout
  val_views: 16
optim:
  batch_size: 1
  iterations: 4000
  lr: 0.0003
  lr_final: 0.00005
  decay_start: 0.1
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
keep_every: 2000
out: .cache/grasping/runs/finetune

# Contact-GraspNet with the paper's MLP widths (2.3 M parameters) at cpu_small's point counts for a 2-core
# CPU: 8192 input points, 1024 / 256 / 64 centroids, [16, 32, 64] neighbours per branch. About 85 minutes
# alone at 2.0 it/s on two threads. Measured and not shipped (the model card): on the pick experiment it did
# no better than cpu_small. Validation loss on heldout_val (a second held-out split, seed 1), so that the
# test split (heldout) stays unseen until the final evaluation.
# Data: as cpu_small.yaml, plus the validation split:
#   python -m grasping.data.generate scenes --split heldout --objects 150 --count 40 --seed 1 \
#       --out .cache/grasping/datasets/heldout_val --workers 2
# Train: python -m grasping.train --config grasping/configs/cpu_medium.yaml   (resumes if interrupted)
name: cpu_medium
seed: 0
device: auto
threads: 2           # 2.0 it/s; give it both cores
model:
  preset: cpu_medium   # grasping.train PRESETS
data:
  train: .cache/grasping/datasets/train
  val: .cache/grasping/datasets/heldout_val
  val_views: 16
optim:
  batch_size: 1
  iterations: 10000
  lr: 0.001
  lr_final: 0.0001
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
out: .cache/grasping/runs/cpu_medium

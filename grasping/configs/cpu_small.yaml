# Contact-GraspNet sized for a 2-core CPU (about 75 minutes at 2.2 it/s): half-width MLPs, 8192 input points,
# 1024 contact candidates, [16, 32, 64] neighbours per branch (grasping.train PRESETS["cpu_small"]).
# Data: python -m grasping.data.generate annotate --split train --count 1200
#       python -m grasping.data.generate annotate --split heldout --count 150
#       python -m grasping.data.generate scenes --split train --objects 1200 --count 2000 --out .cache/grasping/datasets/train
#       python -m grasping.data.generate scenes --split heldout --objects 150 --count 40 --out .cache/grasping/datasets/heldout
# Train: python -m grasping.train --config grasping/configs/cpu_small.yaml   (resumes if interrupted)
name: cpu_small
seed: 0
device: auto
threads: 1           # 2.4 it/s on one thread; two threads are slower when another job shares the cores
model:
  preset: cpu_small
data:
  train: .cache/grasping/datasets/train
  val: .cache/grasping/datasets/heldout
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
  direction: 1.0    # not in the paper (0 there): the release's optional cosine term; avoids ADD-S's
                    # baseline-out-of-object minimum in a short CPU run
  top_k: 256        # the paper's 512 of 2048 contact candidates, scaled to 1024
log_every: 10
val_every: 500
checkpoint_every: 100
keep_every: 2000
out: .cache/grasping/runs/cpu_small

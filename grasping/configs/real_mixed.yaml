# Contact-GraspNet cpu_small fine-tuned towards a user's table (issue 20): the shipped network's weights, then
# the mixed layout (single objects, sparse and cluttered tables, cameras 0.6-1.3 m away, half the views cropped
# to an object's local region; grasping.data.scenes.LAYOUTS) over the procedural families, new ones included
# (rounded boxes, fruit-like blobs, tools lying flat, lidded containers). A long run that accumulates over many
# sessions: its folder (checkpoint_last.pt, train_state.pt, logs) is committed, and `make train-real` resumes
# it on a fresh clone after regenerating the data (every step skips what exists).
name: real_mixed
seed: 2
device: auto
threads: 1
init: models/contact_graspnet/contact_graspnet.pt
model:
  preset: cpu_small
data:
  train: .cache/grasping/datasets/train_mixed
  val: .cache/grasping/datasets/heldout_mixed
  val_views: 16
optim:
  batch_size: 1
  iterations: 60000
  lr: 0.0003
  lr_final: 0.00003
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
keep_every: 0
out: models/contact_graspnet/runs/real_mixed

# Contact-GraspNet cpu_small, the grasp-quality score run (real_mixed_grasp) continued from the end of its
# schedule (step 30000) on twice the training objects: its 2000 scenes of train objects 0..1199 plus 2000 new
# scenes (seed 1) drawn from train objects 0..2399 and the five robosuite meshes of models/training_meshes
# (issue 20, item 4: on 64 held-out validation views the pose heads' `good` share was 0.24 against 0.4 on
# training views). Same losses; the learning rate starts again lower and decays over the longer schedule.
name: real_mixed_grasp_b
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
  direction: 1.0
  top_k: 256
  score_target: grasp
  grasp_tolerance: 0.02
log_every: 10
val_every: 500
checkpoint_every: 100
keep_every: 10000
out: models/contact_graspnet/runs/real_mixed_grasp_b

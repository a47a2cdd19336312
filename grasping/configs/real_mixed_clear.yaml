# Contact-GraspNet cpu_small, the grasp-quality score run (real_mixed_grasp) continued from the end of its
# schedule (step 30000) with the score's target `clear`: the network's own grasp at a point counts as positive
# only when it lies within 2 cm ADD-S of a label grasp, opens to it, and its hand at the commanded opening holds
# none of the input cloud's points (issue 20: at step 20000, 34 % of the top-1 hands on the tune views and 51 %
# on held-out procedural views were not clear of their object, nearly all of them also fully open: a pose the
# score ranked first that no label supports). On twice the training objects: its 2000 scenes of train objects
# 0..1199 plus 2000 scenes (seed 1) drawn from train objects 0..2399 and the five robosuite meshes of
# models/training_meshes. The learning rate starts again lower and decays over the longer schedule.
name: real_mixed_clear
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
  score_target: clear
  grasp_tolerance: 0.02
log_every: 10
val_every: 500
checkpoint_every: 100
keep_every: 10000
out: models/contact_graspnet/runs/real_mixed_clear

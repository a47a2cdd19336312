# Contact-GraspNet cpu_small: the clear-score run (real_mixed_clear) forked at its step 11700 with the listwise
# top-1 term (loss.rank, grasping.contact_graspnet.losses.rank_loss) added: the network alone is used for its
# highest-scored grasp, and at step 11700 that grasp is good and clear on a fifth of the validation views or
# fewer while a quarter of the positive points hold such a grasp (issue 20). Everything else is the clear run's:
# the same data, and its learning rate from step 11700 on (3.65e-5 decaying to 1e-5 over its remaining 48300
# iterations), so that the fork and the clear run compare at equal steps from the same weights.
# checkpoint_0007000.pt is kept from the first session's paired comparison (keep_every was 1000 then).
name: real_mixed_rank
seed: 4
device: auto
threads: 1
init: models/contact_graspnet/runs/real_mixed_clear/checkpoint_0011700.pt
model:
  preset: cpu_small
data:
  train: [.cache/grasping/datasets/train_mixed, .cache/grasping/datasets/train_mixed_b]
  val: .cache/grasping/datasets/heldout_mixed
  val_views: 16
optim:
  batch_size: 1
  iterations: 48300
  lr: 0.0000365
  lr_final: 0.00001
  decay_start: 0.0
  grad_clip: 10.0
loss:
  score: 1.0
  add_s: 10.0
  width: 1.0
  direction: 1.0
  rank: 0.3
  top_k: 256
  score_target: clear
  grasp_tolerance: 0.02
log_every: 10
val_every: 500
checkpoint_every: 100
keep_every: 10000
out: models/contact_graspnet/runs/real_mixed_rank

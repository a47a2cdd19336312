"""Offline training data for Contact-GraspNet: procedural objects, grasp annotation, scenes, rendering, labels.

Pipeline (each stage cached on disk under ``.cache/grasping/`` and resumable):

``objects`` (seeded procedural meshes) -> ``annotate`` (dense analytic grasp labels per object, a Drake
physics check for a sample) -> ``scenes`` (8-12 objects on a table, scene-collision-free grasps) ->
``render`` (depth views with the simulated camera's intrinsics and noise) -> ``labels`` (per-point
contact labels, 5 mm radius) -> a dataset folder that ``grasping.train`` streams.
"""

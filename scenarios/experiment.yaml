# The cluttered-table robot study of Contact-GraspNet, in simulation:
# 9 scenes, 51 targets, at most two attempts per target, no rearranging.
# Run: pickplace experiment scenarios/experiment.yaml --generator contact_graspnet antipodal --workers 2
scenes: [scene_01.yaml, scene_02.yaml, scene_03.yaml, scene_04.yaml, scene_05.yaml,
         scene_06.yaml, scene_07.yaml, scene_08.yaml, scene_09.yaml]
max_attempts: 2
max_attempt_time: 60.0
seed: 2021

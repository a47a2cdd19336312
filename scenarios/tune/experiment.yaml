# The tune set of the pick experiment: the nine report scenes' object lists at new poses and pick orders
# (tools/make_scenes.py --seed 3031 --out scenarios/tune --title "Tune scene"). Pick-side settings are
# chosen on runs and replays of these scenes, then confirmed on scenarios/experiment.yaml, never the
# other way round.
# Run: pickplace experiment scenarios/tune/experiment.yaml --generator contact_graspnet --out out/tune
scenes: [scene_01.yaml, scene_02.yaml, scene_03.yaml, scene_04.yaml, scene_05.yaml,
         scene_06.yaml, scene_07.yaml, scene_08.yaml, scene_09.yaml]
max_attempts: 2
max_attempt_time: 60.0
seed: 3031

# One scene, two targets: the experiment's smoke test (tests/pickplace/test_experiment.py).
scenes: [smoke.yaml]
max_attempts: 2
max_attempt_time: 40.0
seed: 5

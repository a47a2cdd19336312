"""What a user imports at run time pulls in no training or evaluation code (issue 21: a house that shows itself)."""
import subprocess
import sys

import pytest

RUN_TIME = ["grasping.contact_graspnet.inference", "grasping.rescore", "grasping.antipodal", "grasping.system",
            "grasping.api", "grasping.types", "grasping.gripper", "grasping.camera"]
TRAINING = ("evaluate", "evaluate_real", "train", "compare", "curves", "rescore_train", "bench", "bench_predict",
            "bench_service", "data", "benchmarks")


@pytest.mark.parametrize("module", RUN_TIME)
def test_run_time_modules_do_not_import_training_code(module):
    code = ("import importlib, sys; importlib.import_module(%r); "
            "print(sorted(k for k in sys.modules if k.startswith('grasping.') and k.split('.')[1] in %r))"
            % (module, TRAINING))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", out

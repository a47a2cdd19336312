import numpy as np

from grasping import bench
from grasping.contact_graspnet.inference import ContactGraspNetGenerator
from grasping.contact_graspnet.model import ContactGraspNet


def test_time_stages_reports_every_stage(small_config, scene_cloud):
    gen = ContactGraspNetGenerator(ContactGraspNet(small_config()))
    times = bench.time_stages(gen, scene_cloud.points_C, runs=2, warmup=1)
    assert set(times) == {*bench.STAGES, "forward", "predict"}
    assert all(len(v) == 2 and min(v) > 0 for v in times.values())
    np.testing.assert_allclose(times["forward"], np.sum([times[k] for k in bench.STAGES[:4]], axis=0))


def test_section_is_formatted_for_benchmarks_md():
    times = {k: [0.001, 0.003, 0.002] for k in (*bench.STAGES, "forward", "predict")}
    section = bench.format_section({"cpu": times}, "python -m grasping.bench", 3, 1, (0.5, 0.7))
    assert section.startswith("## Grasp generation\n") and "| 2.0 (1.0) |" in section
    assert "python -m grasping.bench" in section and "cores" in section

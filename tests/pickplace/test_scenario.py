"""Scenario files: good ones load into typed structs; bad ones give errors naming file, key and expectation."""
import dataclasses
import os
import textwrap

import numpy as np
import pytest

from pickplace.scenario import ScenarioError, load_scenario, look_at


def write(tmp_path, text, name="scenario.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_demo_loads_typed(demo_path):
    s = load_scenario(demo_path)
    assert s.simulation_duration == 2.0
    assert s.random_seed == 7
    assert s.plant_config.time_step == pytest.approx(0.002)
    assert s.plant_config.discrete_contact_approximation == "sap"
    assert len(s.objects) >= 6
    assert len({o.name for o in s.objects}) == len(s.objects)
    cam = s.cameras[0]
    assert (cam.config.width, cam.config.height) == (640, 480)
    assert cam.config.focal.x == pytest.approx(615.0)
    assert cam.config.z_near == pytest.approx(0.2) and cam.config.z_far == pytest.approx(2.5)
    assert cam.depth_noise.sigma == pytest.approx(0.001)
    X = s.objects[0].X_WO.GetDeterministicValue()
    np.testing.assert_allclose(X.translation(), [0.62, 0.22, 0.0005])
    np.testing.assert_allclose(X.rotation().ToRollPitchYaw().vector(), [0, 0, np.pi / 2], atol=1e-12)
    assert s.base_dir == demo_path.parent.resolve()


def test_defaults_fill_missing_sections(tmp_path):
    s = load_scenario(write(tmp_path, "random_seed: 3\n"))
    assert s.random_seed == 3
    assert s.objects == [] and s.cameras == []
    assert len(s.robot.initial_positions) == 7
    assert s.robot.hand_force_limit == pytest.approx(40.0)


def test_unknown_key_names_file_and_key_path(tmp_path):
    path = write(tmp_path, """
        objects:
          - name: a
            model: apple
            X_WO: {translation: [0.5, 0, 0]}
            colour: red
        """)
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    msg = str(err.value)
    assert str(path) in msg and "objects[0].colour" in msg and "unknown key" in msg
    assert "mass_kg" in msg  # lists the keys it expected


def test_unknown_top_level_key_suggests_close_match(tmp_path):
    with pytest.raises(ScenarioError, match=r"simulaton_duration: unknown key \(did you mean 'simulation_duration'"):
        load_scenario(write(tmp_path, "simulaton_duration: 1.0\n"))


def test_unknown_key_inside_drake_struct(tmp_path):
    with pytest.raises(ScenarioError, match=r"plant_config\.timestep: unknown key"):
        load_scenario(write(tmp_path, "plant_config: {timestep: 0.001}\n"))


@pytest.mark.parametrize("text, key, expected", [
    ("simulation_duration: fast\n", "simulation_duration", "expected a number, got 'fast'"),
    ("random_seed: 1.5\n", "random_seed", "expected an integer, got 1.5"),
    ("robot: {initial_positions: 0.3}\n", "robot.initial_positions", "expected a list"),
    ("cameras: [{config: {width: wide}}]\n", "cameras[0].config.width", "expected an integer, got 'wide'"),
    ("bin: {enabled: 2}\n", "bin.enabled", "expected true or false, got 2"),
])
def test_wrong_type_names_key_and_expectation(tmp_path, text, key, expected):
    path = write(tmp_path, text)
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    msg = str(err.value)
    assert str(path) in msg and key in msg and expected in msg


def test_missing_mesh_file(tmp_path):
    path = write(tmp_path, """
        objects:
          - {name: thing, model: meshes/does_not_exist.obj}
        """)
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    msg = str(err.value)
    assert str(path) in msg and "objects[0].model" in msg
    assert "file not found" in msg and str(tmp_path / "meshes" / "does_not_exist.obj") in msg


def test_mass_only_for_meshes(tmp_path):
    with pytest.raises(ScenarioError, match=r"objects\[0\]\.mass_kg: mass_kg applies to meshes only"):
        load_scenario(write(tmp_path, "objects: [{name: m, model: mug, mass_kg: 0.2}]\n"))


def test_unknown_library_object_suggests(tmp_path):
    with pytest.raises(ScenarioError, match=r"objects\[0\]\.model: Unknown library object 'mugg'\. Did you mean 'mug'"):
        load_scenario(write(tmp_path, "objects: [{name: m, model: mugg}]\n"))


def test_wrong_mesh_suffix(tmp_path):
    (tmp_path / "thing.dae").write_text("")
    with pytest.raises(ScenarioError, match=r"objects\[0\]\.model: Unsupported object model 'thing.dae'"):
        load_scenario(write(tmp_path, "objects: [{name: m, model: thing.dae}]\n"))


@pytest.mark.parametrize("text, key", [
    ("robot: {initial_positions: [0, 0, 0]}\n", "robot.initial_positions: expected 7 joint positions"),
    ("robot: {initial_hand_width: 0.2}\n", "robot.initial_hand_width: expected >= 0 and <= 0.08 m, got 0.2"),
    ("objects: [{name: a, model: apple}, {name: a, model: mug}]\n", "objects[1].name: name 'a' is already used"),
    ("cameras: [{config: {depth: false}}]\n", "cameras[0].config.depth: an RGB-D camera needs depth: true"),
    ("cameras: [{config: {depth: true, z_near: 2.0, z_far: 1.0}}]\n", "cameras[0].config.z_near/z_far"),
    ("grasp_generator: {kind: magic}\n", "grasp_generator.kind: expected contact_graspnet, antipodal or an import path"),
    ("grasp_generator: {inference: {forward_passes: 0}}\n", "grasp_generator.inference.forward_passes: expected >= 1 and <= 64, got 0"),
    ("grasp_generator: {inference: {reorient_deg: 120}}\n", "grasp_generator.inference.reorient_deg: expected >= 0 and <= 90 deg, got 120"),
    ("grasp_generator: {inference: {keep_best: -3}}\n", "grasp_generator.inference.keep_best: expected >= 0 and <= 10000, got -3"),
    ("grasp_generator: {inference: {seat_depth: 0.3}}\n", "grasp_generator.inference.seat_depth: expected >= 0 and <= 0.05 m, got 0.3"),
    ("grasp_generator: {inference: {level_deg: -5}}\n", "grasp_generator.inference.level_deg: expected >= 0 and <= 90 deg, got -5"),
    ("grasp_generator: {inference: {shadow_depth: -0.01}}\n", "grasp_generator.inference.shadow_depth: expected >= 0 and <= 0.2 m, got -0.01"),
    ("grasp_generator: {inference: {own_shadow_depth: 1}}\n", "grasp_generator.inference.own_shadow_depth: expected >= 0 and <= 0.2 m, got 1"),
    ("grasp_generator: {max_grasps: 0}\n", "grasp_generator.max_grasps: expected >= 1 and <= 10000"),
    ("grasp_generator: {inference: {region_edge: [0.6, 0.3]}}\n", "grasp_generator.inference.region_edge: expected [min, max] with min <= max"),
    ("plant_config: {time_step: 0.0}\n", "plant_config.time_step: expected a discrete plant"),
    ("filter: {ik_joint_margin: 0.8}\n", "filter.ik_joint_margin: expected >= 0 and <= 0.5 rad, got 0.8"),
    ("planner: {ik_joint_margin: 0.1}\n", "planner.ik_joint_margin: unknown key"),
])
def test_semantic_errors(tmp_path, text, key):
    with pytest.raises(ScenarioError) as err:
        load_scenario(write(tmp_path, text))
    assert key in str(err.value)


def test_bad_yaml_and_missing_file(tmp_path):
    with pytest.raises(ScenarioError, match="scenario file not found"):
        load_scenario(tmp_path / "nope.yaml")
    with pytest.raises(ScenarioError, match="not valid YAML"):
        load_scenario(write(tmp_path, "objects: [\n"))
    with pytest.raises(ScenarioError, match="expected a mapping of scenario keys"):
        load_scenario(write(tmp_path, "- 1\n- 2\n"))


def test_look_at_points_camera_z_at_target():
    X_WC = look_at([1.0, 0.0, 1.0], [0.0, 0.0, 0.0])
    z = X_WC.rotation().matrix()[:, 2]
    np.testing.assert_allclose(z, np.array([-1.0, 0.0, -1.0]) / np.sqrt(2), atol=1e-12)
    # Image "down" (+y) points downward in the world for a camera looking forward.
    assert X_WC.rotation().matrix()[2, 1] < 0
    np.testing.assert_allclose(X_WC.rotation().matrix().T @ X_WC.rotation().matrix(), np.eye(3), atol=1e-12)


def test_a_scenarios_checkpoint_is_read_once_per_file_version(tmp_path, monkeypatch):
    """Checking the checkpoint and reading its settings share one read; more scenarios of the same file read
    nothing more; a rewritten file is read again."""
    from grasping.contact_graspnet import checkpoint as ck

    reads = []
    real = ck.read_checkpoint
    monkeypatch.setattr(ck, "read_checkpoint", lambda path, **kw: reads.append(str(path)) or real(path, **kw))
    copy = tmp_path / "net.pt"
    copy.write_bytes(ck.DEFAULT_CHECKPOINT.read_bytes())
    for _ in range(3):
        load_scenario(write(tmp_path, f"grasp_generator: {{checkpoint: {copy}}}\n"))
    assert reads == [str(copy.resolve())]
    os.utime(copy, ns=(1, 1))  # the same bytes with another modification time: another file version
    load_scenario(write(tmp_path, f"grasp_generator: {{checkpoint: {copy}}}\n"))
    assert len(reads) == 2


def test_inference_settings_are_the_checkpoints_with_the_scenarios_on_top(tmp_path):
    """A scenario's grasp_generator.inference replaces single settings of those its checkpoint carries; the
    generator the sequencer builds runs with exactly that."""
    from grasping.contact_graspnet.checkpoint import DEFAULT_CHECKPOINT, read_checkpoint, save_checkpoint
    from grasping.contact_graspnet.model import ContactGraspNet
    from grasping.contact_graspnet.settings import InferenceConfig, checkpoint_inference
    from pickplace.sequencer import make_grasp_generator

    net = ContactGraspNet.from_checkpoint()
    shipped_metadata = read_checkpoint(DEFAULT_CHECKPOINT)["metadata"]
    carried = InferenceConfig(score_threshold=0.05, fallback_threshold=0.04, keep_best=3)
    ckpt = save_checkpoint(net, tmp_path / "calibrated.pt", {**shipped_metadata, "inference": carried.to_dict()})
    scenario = load_scenario(write(tmp_path, f"grasp_generator: {{checkpoint: {ckpt}, inference: "
                                             "{keep_best: 7, reorient_deg: 0}}\n"))
    assert scenario.grasp_generator.inference.given() == {"forward_passes": 8, "keep_best": 7, "reorient_deg": 0.0}
    config = make_grasp_generator(scenario.grasp_generator).config
    assert config == InferenceConfig(score_threshold=0.05, fallback_threshold=0.04, keep_best=7, reorient_deg=0.0,
                                     forward_passes=8)
    shipped = make_grasp_generator(load_scenario(write(tmp_path, "{}\n")).grasp_generator).config
    assert shipped == dataclasses.replace(checkpoint_inference(shipped_metadata), forward_passes=8)
    bare = save_checkpoint(net, tmp_path / "bare.pt", {k: v for k, v in shipped_metadata.items() if k != "inference"})
    config = make_grasp_generator(load_scenario(write(tmp_path, f"grasp_generator: {{checkpoint: {bare}}}\n"))
                                  .grasp_generator).config
    assert config == InferenceConfig(forward_passes=8)  # a checkpoint without settings: the defaults
    with pytest.raises(ScenarioError, match=r"grasp_generator.inference.fallback_threshold: expected <= "
                                            r"score_threshold \(0.03\), got 0.04"):
        load_scenario(write(tmp_path, f"grasp_generator: {{checkpoint: {ckpt}, inference: {{score_threshold: 0.03}}}}\n"))
    with pytest.raises(ScenarioError, match=r"grasp_generator.inference.magic"):
        load_scenario(write(tmp_path, "grasp_generator: {inference: {magic: 1}}\n"))


@pytest.mark.parametrize("text, expected", [
    ("simulation_duration: .inf\n", "simulation_duration: expected a finite number, got inf"),
    ("simulation_duration: .nan\n", "simulation_duration: expected a finite number, got nan"),
    ("simulation_duration: 1e400\n", "simulation_duration: expected a finite number, got inf"),
    ("bin:\n  X_WB:\n    translation: [-.inf, 0.2, 0]\n", "bin.X_WB.translation[0]: expected a finite number"),
    ("robot: {initial_hand_width: 0.05}\nrobot: {initial_hand_width: 0.06}\n", "key 'robot' is given twice"),
    ("a: " + "[" * 1000 + "]" * 1000 + "\n", "nested too deeply"),
    ("a0: &a0 [x, x, x, x, x, x, x, x, x]\n"
     + "".join(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]\n" for i in range(1, 9))
     + "targets: *a8\n", "more than 200000 values once YAML aliases are expanded"),
])
def test_non_finite_numbers_duplicate_keys_and_bombs_are_refused(tmp_path, text, expected):
    path = tmp_path / "scenario.yaml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    msg = str(err.value)
    assert msg.startswith(str(path)) and expected in msg and "\n" not in msg


def test_exponent_without_a_dot_is_a_number(tmp_path):
    assert load_scenario(write(tmp_path, "plant_config: {time_step: 1e-3}\n")).plant_config.time_step == 0.001


CAMERA = ("cameras:\n  - config:\n      name: c\n      depth: true\n      focal: !FocalLength {{x: {fx}, y: 615.0}}\n"
          "      center_x: {cx}\n      width: {w}\n")


@pytest.mark.parametrize("text, expected", [
    ("objects: [{name: a, model: apple, X_WO: {translation: [null, 0.2, 0]}}]\n",
     "objects[0].X_WO.translation[0]: expected a number, got None"),
    ("objects: [{name: a, model: apple, X_WO: {translation: [true, 0.2, 0]}}]\n",
     "objects[0].X_WO.translation[0]: expected a number, got True"),
    ("objects: [{name: a, model: apple, X_WO: {translation: ['1.0', 0.2, 0]}}]\n",
     "objects[0].X_WO.translation[0]: expected a number, got '1.0'"),
    ("objects: [{name: a, model: apple, X_WO: {translation: [0.5, 0.2]}}]\n",
     "objects[0].X_WO.translation: expected 3 numbers, got 2"),
    ("objects: [{name: a, model: apple, X_WO: {translation: [1e30, 0.2, 0]}}]\n",
     "objects[0].X_WO.translation: expected coordinates within +-100 m"),
    ("objects: [{name: a, model: apple, X_WO: {rotation: !Rpy {deg: [0, 0, 1e20]}}}]\n",
     "objects[0].X_WO.rotation: expected roll, pitch, yaw within +-360 deg"),
    ("objects: [{name: a, model: apple, X_WO: {rotation: !Rpy {deg: [0, true, 0]}}}]\n",
     "objects[0].X_WO.rotation.deg[1]: expected a number, got True"),
    (CAMERA.format(fx=-615, cx=319.5, w=640), "cameras[0].config.focal.x: expected > 0 and <= 100000 px, got -615"),
    (CAMERA.format(fx=615, cx=5000, w=640), "cameras[0].config.center_x: expected 0 .. 640 px"),
    (CAMERA.format(fx=615, cx=319.5, w=-640), "cameras[0].config.width: expected 1 .. 8192 px, got -640"),
    ("simulation_duration: 1e12\n", "simulation_duration: expected > 0 and <= 3600 s, got 1000000000000.0"),
    ("random_seed: -5\n", "random_seed: expected >= 0 and <= 4294967295, got -5"),
    ("robot: {hand_force_limit: 1e12}\n", "robot.hand_force_limit: expected > 0 and <= 1000 N"),
    ("robot: {arm_kp: [600, 600, 600, 600, 250, 150, 0]}\n", "robot.arm_kp[6]: expected > 0 and <= 100000 N m/rad"),
    ("table: {size: [1e6, 1, 0.05]}\n", "table.size[0]: expected > 0 and <= 10 m, got 1000000.0"),
    ("plant_config: {time_step: 10.0}\n", "plant_config.time_step: expected a discrete plant, time_step > 0 and <= 0.1 s"),
    ("planner: {velocity_scale: 3}\n", "planner.velocity_scale: expected > 0 and <= 1, got 3"),
    ("grasp_generator: {inference: {score_threshold: 2}}\n", "grasp_generator.inference.score_threshold: expected >= 0 and <= 1, got 2"),
    ("grasp_generator: {checkpoint: missing.pt}\n", "grasp_generator.checkpoint: checkpoint file not found"),
    ("objects: [{name: m, model: MESH, mass_kg: 0}]\n", "objects[0].mass_kg: expected > 0 and <= 1000 kg, got 0"),
    ("objects: [{name: m, model: MESH, mass_kg: 1e12}]\n", "objects[0].mass_kg: expected > 0 and <= 1000 kg"),
    ("objects: [{name: m, model: TEXT}]\n", "objects[0].model: ", ),
    ("robot: {model: URDF}\n", "robot.model: "),
    ("grasp_generator: {checkpoint: TEXT}\n", "grasp_generator.checkpoint: "),
])
def test_out_of_range_and_malformed_values_are_one_line_errors(tmp_path, text, expected):
    mesh = tmp_path / "cube.obj"
    mesh.write_text("v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\nv 0 0 0.05\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n")
    (tmp_path / "notes.obj").write_text("hello, this is not a mesh\n")
    (tmp_path / "robot.urdf").write_text("<html><body>not a robot</body></html>\n")
    text = text.replace("MESH", str(mesh)).replace("TEXT", str(tmp_path / "notes.obj"))
    text = text.replace("URDF", str(tmp_path / "robot.urdf"))
    path = write(tmp_path, text)
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    msg = str(err.value)
    assert msg.startswith(str(path)) and expected in msg and "\n" not in msg, msg


def test_user_files_must_be_what_they_claim(tmp_path):
    from pickplace.objects import check_model_file

    (tmp_path / "notes.obj").write_text("hello\n")
    with pytest.raises(ValueError, match=r"notes\.obj: not a \.obj mesh: it holds no triangles"):
        check_model_file(tmp_path / "notes.obj")
    (tmp_path / "robot.urdf").write_text("<html/>\n")
    with pytest.raises(ValueError, match=r"robot\.urdf: not a \.urdf file: its root element is <html>, expected <robot>"):
        check_model_file(tmp_path / "robot.urdf")
    (tmp_path / "scene.sdf").write_bytes(b"\xff\xfe garbage")
    with pytest.raises(ValueError, match=r"scene\.sdf: not a readable \.sdf file"):
        check_model_file(tmp_path / "scene.sdf")


def test_a_target_under_the_bin_is_refused(tmp_path):
    text = ("bin: {X_WB: {translation: [0.5, 0.1, 0]}}\n"
            "objects: [{name: a, model: apple, X_WO: {translation: [0.5, 0.12, 0.01]}}]\ntargets: [a]\n")
    with pytest.raises(ScenarioError, match=r"targets\[0\]: 'a' starts where the bin is"):
        load_scenario(write(tmp_path, text))
    load_scenario(write(tmp_path, text.replace("[0.5, 0.12, 0.01]", "[0.5, 0.5, 0.01]")))

"""Smoke test of the training script: a tiny network on one tiny scene; loss decreases, checkpoints load,
an interrupted run resumes where it stopped."""

import csv
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from grasping import train as T
from grasping.contact_graspnet.checkpoint import load_checkpoint, save_checkpoint
from grasping.contact_graspnet.model import ContactGraspNet
from grasping.contact_graspnet.settings import InferenceConfig
from grasping.data.tiny import make_tiny_dataset


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("smoke")
    return make_tiny_dataset(root / "ds", root / "cache", n_objects=10, n_scenes=1, n_views=2, n_store=3000)


def _config(out, data, iterations):
    cfg = T.load_config(T.REPO / "grasping" / "configs" / "tiny.yaml", {"out": str(out)})
    cfg["data"]["train"] = str(data)
    cfg["optim"]["iterations"] = iterations
    cfg["optim"]["decay_start"] = 1.0
    cfg["log_every"] = 1
    cfg["checkpoint_every"] = 5
    return cfg


def _losses(out):
    return [float(r["total"]) for r in csv.DictReader(open(out / "log.csv")) if r["total"]]


def test_loss_decreases_and_checkpoint_loads(dataset, tmp_path):
    out = tmp_path / "run"
    summary = T.train(_config(out, dataset, 40), progress=False)
    assert summary["step"] == 40
    losses = _losses(out)
    assert len(losses) == 40 and np.mean(losses[-8:]) < 0.8 * np.mean(losses[:8])
    net = ContactGraspNet.from_checkpoint(out / "checkpoint_last.pt")
    assert net.config == T.model_config("tiny")
    meta = torch.load(out / "checkpoint_last.pt", weights_only=True)["metadata"]
    assert meta["step"] == 40 and meta["train_config"]["name"] == "tiny"
    # the settings it runs with: the defaults till calibrated, batch norm as trained (statistics of each cloud
    # after one cloud per batch, else the running ones)
    batch = meta["train_config"]["optim"]["batch_size"]
    assert meta["inference"] == {**InferenceConfig().to_dict(),
                                 "norm_statistics": "view" if batch == 1 else "running"}
    rows = [json.loads(line) for line in open(out / "log.jsonl")]
    assert {"score", "add_s", "width", "total", "lr", "it_per_s"} <= set(rows[-1])


def test_resume_continues_exactly(dataset, tmp_path):
    straight = tmp_path / "straight"
    T.train(_config(straight, dataset, 10), progress=False)
    split = tmp_path / "split"
    T.train(_config(split, dataset, 10), progress=False, max_steps=5)
    assert T.loaded_step(split / "checkpoint_last.pt") == 5
    T.train(_config(split, dataset, 10), progress=False)
    a = torch.load(straight / "checkpoint_last.pt", weights_only=True)["state_dict"]
    b = torch.load(split / "checkpoint_last.pt", weights_only=True)["state_dict"]
    assert all(torch.allclose(a[k].float(), b[k].float(), atol=1e-5) for k in a)
    assert _losses(split)[5:] == pytest.approx(_losses(straight)[5:], rel=1e-4)


def test_model_presets_and_config_errors():
    assert T.model_config("paper") == T.ContactGraspNetConfig()
    assert T.model_config({"preset": "tiny", "head_dropout": 0.1}).head_dropout == 0.1
    assert T.model_config(T.load_config(None, {"model": {"preset": "tiny"}})["model"]) == T.model_config("tiny")
    with pytest.raises(ValueError, match="huge"):
        T.model_config({"preset": "huge"})


@pytest.mark.parametrize(("override", "message"), [
    ({"optimm": {}}, "optimm"),
    ({"optim": {"lr": float("nan")}}, r"optim\.lr: expected a finite number, got nan"),
    ({"loss": {"add_s": float("inf")}}, r"loss\.add_s: expected a finite number, got inf"),
    ({"optim": {"iterations": 2.5}}, "iterations"),
    ({"optim": {"lr": -1.0}}, r"optim\.lr: expected >= 0 and <= 1, got -1\.0"),
    ({"optim": {"lr": 1e-3, "lr_final": 0.0}}, r"optim\.lr_final: expected > 0 when optim\.lr is > 0, got 0\.0"),
    ({"model": {"head_dropout": 1.0}}, r"model\.head_dropout: expected a number in \[0, 1\), got 1\.0"),
    ({"keep_every": -1}, r"keep_every: expected >= 0 and <= 1000000000, got -1"),
    ({"data": {"roll_deg": 200.0}}, r"data\.roll_deg: expected >= 0 and <= 180 degrees, got 200\.0"),
    ({"model": {"n_points": 0}}, r"model\.n_points: expected >= 1 and <= 1000000, got 0"),
    ({"loss": {"score_target": "foo"}}, "loss.score_target: expected one of"),
    ({"device": "tpu"}, "device: expected auto, cpu or cuda"),
])
def test_a_bad_config_value_is_a_one_line_error_naming_the_file_and_key(tmp_path, override, message):
    path = tmp_path / "bad.yaml"
    path.write_text("name: bad\n")
    with pytest.raises(ValueError, match=message) as err:
        T.load_config(path, override)
    assert str(err.value).startswith(f"{path}: ") and "\n" not in str(err.value)


def test_a_config_edited_after_loading_is_checked_again_when_training_starts(tmp_path):
    cfg = T.load_config(T.REPO / "grasping" / "configs" / "tiny.yaml", {"out": str(tmp_path / "run")})
    cfg["optim"]["batch_size"] = 0
    with pytest.raises(ValueError, match=r"optim\.batch_size: expected >= 1 and <= 4096, got 0"):
        T.train(cfg, progress=False)
    assert not (tmp_path / "run").exists()


def test_json_and_yaml_configs_load_alike(tmp_path):
    yaml_cfg = T.load_config(T.REPO / "grasping" / "configs" / "real_mixed_clear.yaml")
    path = tmp_path / "same.json"
    path.write_text(json.dumps(yaml_cfg))
    assert T.load_config(path) == yaml_cfg
    assert yaml_cfg["loss"]["score_target"] == "clear" and len(yaml_cfg["data"]["train"]) == 2


def test_init_starts_from_a_checkpoint_and_rejects_another_network(dataset, tmp_path):
    first = tmp_path / "first"
    T.train(_config(first, dataset, 20), progress=False)
    fine = tmp_path / "fine"
    cfg = _config(fine, dataset, 1)
    cfg["init"] = str(first / "checkpoint_last.pt")
    cfg["optim"]["lr"] = cfg["optim"]["lr_final"] = 0.0  # a zero step: the weights must be the initial ones
    T.train(cfg, progress=False)
    a = torch.load(first / "checkpoint_last.pt", weights_only=True)["state_dict"]
    b = torch.load(fine / "checkpoint_last.pt", weights_only=True)["state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a if not k.endswith("num_batches_tracked") and "running" not in k)
    # the fine-tuned run starts near the first run's final loss, far below a fresh start
    assert _losses(fine)[0] < 0.8 * _losses(first)[0]
    other = _config(tmp_path / "other", dataset, 1)
    other["model"] = {"preset": "tiny", "head_hidden": 8}
    other["init"] = str(first / "checkpoint_last.pt")
    with pytest.raises(ValueError, match="init.*head_hidden"):
        T.train(other, progress=False)
    missing = _config(tmp_path / "missing", dataset, 1)
    missing["init"] = str(tmp_path / "nope.pt")
    with pytest.raises(FileNotFoundError, match="init.*nope.pt"):
        T.train(missing, progress=False)


def test_finetune_config_starts_from_the_shipped_checkpoint():
    cfg = T.load_config(T.REPO / "grasping" / "configs" / "finetune.yaml")
    net_cfg = T.model_config(cfg["model"])
    state = T.initial_weights(cfg["init"], net_cfg, torch.device("cpu"))
    assert set(state) == set(ContactGraspNet(net_cfg).state_dict())
    assert cfg["optim"]["lr"] < T.load_config(T.REPO / "grasping" / "configs" / "cpu_small.yaml")["optim"]["lr"]


def test_every_shipped_config_builds_its_network():
    configs = sorted((T.REPO / "grasping" / "configs").glob("*.yaml"))
    assert {c.stem for c in configs} >= {"cpu_small", "cpu_medium", "paper", "tiny", "finetune"}
    nets = {c.stem: T.model_config(T.load_config(c)["model"]) for c in configs}
    paper, small, medium = nets["paper"], nets["cpu_small"], nets["cpu_medium"]
    # cpu_medium: the paper's MLP widths at cpu_small's point counts and neighbourhoods
    assert medium.n_points == small.n_points == 8192
    assert [lv.mlps for lv in medium.set_abstraction] == [lv.mlps for lv in paper.set_abstraction]
    assert [(lv.n_centroids, lv.n_samples) for lv in medium.set_abstraction] == \
        [(lv.n_centroids, lv.n_samples) for lv in small.set_abstraction]
    assert (medium.global_mlp, medium.fp_mlps, medium.head_hidden) == (paper.global_mlp, paper.fp_mlps,
                                                                        paper.head_hidden)
    count = lambda cfg: sum(p.numel() for p in ContactGraspNet(cfg).parameters())
    assert count(small) < count(medium) == count(paper)   # the point counts change no weight


def test_committed_runs_resume_where_they_stopped():
    """Every config whose output folder is committed (make train-real on a fresh clone): its init loads, and its
    checkpoint and train state agree on a step within the config's iterations, with the config's network."""
    resumable = []
    for path in sorted((T.REPO / "grasping" / "configs").glob("*.yaml")):
        cfg = T.load_config(path)
        out = T.REPO / cfg["out"]
        if not (out / "train_state.pt").is_file():
            continue
        net_cfg = T.model_config(cfg["model"])
        state = torch.load(out / "train_state.pt", map_location="cpu", weights_only=True)
        assert T.loaded_step(out / "checkpoint_last.pt") == state["step"] <= cfg["optim"]["iterations"], path.name
        assert set(T.initial_weights(out / "checkpoint_last.pt", net_cfg, torch.device("cpu"))) == set(
            ContactGraspNet(net_cfg).state_dict()), path.name
        if cfg["init"]:
            T.initial_weights(cfg["init"], net_cfg, torch.device("cpu"))
        resumable.append(path.stem)
    make = (T.REPO / "Makefile").read_text()
    default = next(line.split("?=")[1].strip() for line in make.splitlines() if line.startswith("TRAIN_REAL_CONFIG"))
    assert Path(default).stem in resumable  # make train-real resumes a committed run
    assert len(resumable) >= 4, resumable


def test_resuming_from_a_train_state_with_a_pickled_payload_runs_nothing(dataset, tmp_path, pickled_payload):
    payload, marker = pickled_payload
    out = tmp_path / "run"
    T.train(_config(out, dataset, 5), progress=False)
    state = torch.load(out / "train_state.pt", weights_only=True)
    state["extra"] = payload
    torch.save(state, out / "train_state.pt")
    with pytest.raises(Exception, match="Weights only load failed|Unsupported global"):
        T.train(_config(out, dataset, 10), progress=False)
    assert not marker.exists()


@pytest.mark.parametrize("target", ["grasp", "clear"])
def test_grasp_score_targets_train_and_log_their_good_and_clear_fractions(dataset, tmp_path, target):
    out = tmp_path / "run"
    cfg = _config(out, dataset, 6)
    cfg["loss"].update(score_target=target, grasp_tolerance=0.02)
    T.train(cfg, progress=False)
    with open(out / "log.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 6 and all(0.0 <= float(r["clear"]) <= float(r["good"]) <= 1.0 for r in rows)
    # resuming keeps the columns the log began with
    cfg["optim"]["iterations"] = 8
    T.train(cfg, progress=False)
    with open(out / "log.csv", newline="") as f:
        lines = list(csv.reader(f))
    assert len(lines) == 9 and {len(line) for line in lines} == {len(lines[0])}


def test_roll_augmentation_turns_points_and_labels_alike(dataset):
    views = T.SceneViews(dataset)
    plain = T.make_batch(views, [0], 512, np.random.default_rng(3), torch.device("cpu"))
    rolled = T.make_batch(views, [0], 512, np.random.default_rng(3), torch.device("cpu"), roll_deg=90.0)
    x0, pos0, X0, w0 = (t[0].numpy() for t in plain)
    x1, pos1, X1, w1 = (t[0].numpy() for t in rolled)
    assert np.array_equal(pos0, pos1) and np.array_equal(w0, w1)  # the same points were drawn
    R = x1.T @ np.linalg.pinv(x0.T)  # the rotation that maps the centred clouds onto each other
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-4)
    np.testing.assert_allclose(R[2], [0, 0, 1], atol=1e-4)  # about the optical axis
    assert abs(R[0, 0]) < 0.9999  # and not by zero
    p = pos0.astype(bool)
    np.testing.assert_allclose(X1[p, :3, :3], R @ X0[p, :3, :3], atol=1e-4)
    np.testing.assert_allclose(X1[p, :3, 3], X0[p, :3, 3] @ R.T, atol=1e-4)  # contacts stay on their points


def test_several_dataset_folders_are_one_training_set(dataset, tmp_path):
    import shutil

    other = tmp_path / "other"
    shutil.copytree(dataset, other)
    (other / "scene_000000.npz").rename(other / "scene_000007.npz")
    both = T.SceneViews([str(dataset), str(other)], max_open=1)
    one = T.SceneViews(dataset)
    assert len(both) == 2 * len(one) and both.n_views == one.n_views
    assert [p.parent for p in both.files] == [dataset, other]
    for i in (0, 1, 0):  # through a one-file cache: each index reads its own folder's file
        np.testing.assert_array_equal(both.view(i * one.n_views)[0], one.view(0)[0])
    meta = json.loads((other / "dataset.json").read_text())
    (other / "dataset.json").write_text(json.dumps({**meta, "n_views": meta["n_views"] + 1}))
    with pytest.raises(ValueError, match="different views per scene"):
        T.SceneViews([dataset, other])
    with pytest.raises(ValueError, match="empty list"):
        T.SceneViews([])
    cfg = _config(tmp_path / "run", dataset, 3)
    cfg["data"]["train"] = [str(dataset), str(dataset)]
    assert T.train(cfg, progress=False)["step"] == 3


def test_evaluate_a_checkpoint_on_the_validation_views_training_logs(dataset, tmp_path, capsys):
    out = tmp_path / "run"
    cfg = _config(out, dataset, 5)
    cfg["data"]["val"], cfg["data"]["val_views"], cfg["val_every"] = str(dataset), 2, 5
    T.train(cfg, progress=False)
    logged = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()][-1]
    got = T.validate(out / "checkpoint_last.pt", cfg)
    assert (got["step"], got["views"]) == (5, 2)
    assert logged["val_statistics"] == T.inference_statistics(cfg)   # validated as the network runs
    for key in ("total", "score", "good", "top1_good", "clear", "top1_clear"):
        assert got[key] == pytest.approx(logged[f"val_{key}"], rel=1e-5, abs=1e-7), key
    assert T.main(["--config", str(T.REPO / "grasping" / "configs" / "tiny.yaml"), "--evaluate",
                   str(out / "checkpoint_last.pt"), "--val-data", str(dataset), "--val-views", "2"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["total"] == pytest.approx(got["total"], rel=1e-5) and printed["views"] == 2
    cfg["data"]["val"] = None
    with pytest.raises(ValueError, match="data.val: expected a validation dataset"):
        T.validate(out / "checkpoint_last.pt", cfg)


def test_compare_two_checkpoints_on_the_same_views_paired(dataset, tmp_path, capsys):
    out = tmp_path / "run"
    cfg = _config(out, dataset, 10)
    cfg["data"]["val"], cfg["data"]["val_views"], cfg["keep_every"] = str(dataset), 2, 5
    cfg["loss"].update(score_target="clear", grasp_tolerance=0.02)
    T.train(cfg, progress=False)
    early, late = out / "checkpoint_0000005.pt", out / "checkpoint_last.pt"
    got = T.compare_checkpoints(early, late, cfg)
    assert (got["a"]["step"], got["b"]["step"], got["views"]) == (5, 10, 2)
    alone = [T.validate(c, cfg) for c in (early, late)]
    for key in ("total", "score", "clear", "top1_clear"):
        term = got["terms"][key]
        assert (term["a"], term["b"]) == pytest.approx((alone[0][key], alone[1][key]), rel=1e-5, abs=1e-7), key
    assert set(got["terms"]["top1_clear"]) >= {"gained", "lost", "p_value"} and 0 <= got["terms"]["top1_clear"]["p_value"] <= 1
    lo, hi = got["terms"]["total"]["difference_ci"]
    assert lo <= got["terms"]["total"]["difference"] <= hi
    same = T.compare_checkpoints(late, late, cfg)["terms"]
    assert same["total"]["difference"] == 0.0 and same["top1_clear"]["gained"] == same["top1_clear"]["lost"] == 0
    model = load_checkpoint(ContactGraspNet, late)
    other = ContactGraspNet(dataclasses.replace(model.config, n_points=model.config.n_points * 2))
    other.load_state_dict(model.state_dict())
    save_checkpoint(other, tmp_path / "wider_input.pt")
    with pytest.raises(ValueError, match=r"takes 1024 input points and .*wider_input.pt 2048; paired views"):
        T.compare_checkpoints(late, tmp_path / "wider_input.pt", cfg)
    assert T.main(["--config", str(T.REPO / "grasping" / "configs" / "tiny.yaml"), "--compare", str(early), str(late),
                   "--val-data", str(dataset), "--val-views", "2"]) == 0
    assert json.loads(capsys.readouterr().out)["views"] == 2


def test_a_network_runs_with_the_batch_norm_statistics_it_was_trained_with():
    assert T.inference_statistics({"optim": {"batch_size": 1}}) == "view"
    assert T.inference_statistics({"optim": {"batch_size": 3}}) == "running"

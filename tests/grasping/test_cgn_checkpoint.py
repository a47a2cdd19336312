import dataclasses

import pytest
import torch

from grasping.contact_graspnet import checkpoint
from grasping.contact_graspnet.checkpoint import CheckpointError, save_checkpoint
from grasping.contact_graspnet.model import ContactGraspNet


@pytest.fixture
def trained(small_config, randomise_batch_norm):
    net = ContactGraspNet(small_config())
    randomise_batch_norm(net)
    return net.eval()


def test_round_trip_gives_identical_outputs(trained, tmp_path):
    path = save_checkpoint(trained, tmp_path / "sub" / "cgn.pt", metadata={"epoch": 3})
    loaded = ContactGraspNet.from_checkpoint(path)
    assert not loaded.training and loaded.config == trained.config
    assert checkpoint.read_checkpoint(path)["metadata"] == {"epoch": 3}
    pts = torch.rand(1, 1024, 3) * 0.3
    with torch.no_grad():
        a, b = trained(pts), loaded(pts)
    for field in ("score_logits", "z1", "z2", "width_logits"):
        assert torch.equal(getattr(a, field), getattr(b, field)), field


def _rewrite(path, mutate):
    data = torch.load(path, weights_only=True)
    mutate(data)
    torch.save(data, path)


def test_missing_extra_and_misshapen_keys_name_the_file_and_key(trained, tmp_path):
    path = save_checkpoint(trained, tmp_path / "cgn.pt")
    key = "score_head.out.weight"

    _rewrite(path, lambda d: d["state_dict"].pop(key))
    with pytest.raises(CheckpointError, match=rf"cgn\.pt.*missing keys \['{key}'\]"):
        ContactGraspNet.from_checkpoint(path)

    save_checkpoint(trained, path)
    _rewrite(path, lambda d: d["state_dict"].update({"extra.weight": torch.zeros(1)}))
    with pytest.raises(CheckpointError, match=r"unexpected keys \['extra.weight'\]"):
        ContactGraspNet.from_checkpoint(path)

    save_checkpoint(trained, path)
    _rewrite(path, lambda d: d["state_dict"].update({key: torch.zeros(2, 32)}))
    with pytest.raises(CheckpointError, match=rf"cgn\.pt: weight '{key}' has shape \(2, 32\)"):
        ContactGraspNet.from_checkpoint(path)

    save_checkpoint(trained, path)
    _rewrite(path, lambda d: d["state_dict"][key].fill_(float("nan")))
    with pytest.raises(CheckpointError, match="NaN"):
        ContactGraspNet.from_checkpoint(path)


def test_wrong_config_is_a_clear_error(trained, tmp_path, small_config):
    path = save_checkpoint(trained, tmp_path / "cgn.pt")
    wider = dataclasses.replace(small_config(), head_hidden=48).to_dict()
    _rewrite(path, lambda d: d.update(config=wider))
    with pytest.raises(CheckpointError, match=r"cgn\.pt: weight '.*head.*' has shape"):
        ContactGraspNet.from_checkpoint(path)
    _rewrite(path, lambda d: d["config"].pop("head_hidden"))
    with pytest.raises(CheckpointError, match=r"invalid 'config'.*missing keys \['head_hidden'\]"):
        ContactGraspNet.from_checkpoint(path)


def test_corrupted_and_foreign_files(trained, tmp_path):
    path = save_checkpoint(trained, tmp_path / "cgn.pt")
    blob = path.read_bytes()
    path.write_bytes(blob[: len(blob) // 2])
    with pytest.raises(CheckpointError, match=r"cgn\.pt: not a readable checkpoint"):
        ContactGraspNet.from_checkpoint(path)
    path.write_bytes(b"garbage" * 100)
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        ContactGraspNet.from_checkpoint(path)
    torch.save(trained.state_dict(), path)
    with pytest.raises(CheckpointError, match="not a Contact-GraspNet checkpoint"):
        ContactGraspNet.from_checkpoint(path)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        ContactGraspNet.from_checkpoint(tmp_path / "nope.pt")


def test_default_checkpoint(trained, tmp_path, monkeypatch):
    monkeypatch.setattr(checkpoint, "DEFAULT_CHECKPOINT", tmp_path / "missing.pt")
    with pytest.raises(FileNotFoundError, match="no trained Contact-GraspNet checkpoint is shipped yet"):
        ContactGraspNet.from_checkpoint()
    shipped = save_checkpoint(trained, tmp_path / "shipped.pt")
    monkeypatch.setattr(checkpoint, "DEFAULT_CHECKPOINT", shipped)
    assert ContactGraspNet.from_checkpoint().config == trained.config
    assert checkpoint.DEFAULT_CHECKPOINT.name == "shipped.pt"


def test_shipped_default_location():
    assert checkpoint.DEFAULT_CHECKPOINT.parts[-3:] == ("models", "contact_graspnet", "contact_graspnet.pt")

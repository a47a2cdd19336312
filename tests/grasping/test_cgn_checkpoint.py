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


def _rewrite(path, mutate, digest=True):
    """Mutate a saved checkpoint; ``digest`` re-signs it (as a file written with such weights would be)."""
    data = torch.load(path, weights_only=True)
    mutate(data)
    if digest:
        data["sha256"] = checkpoint.tensor_digest(data["state_dict"])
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


def test_saved_files_carry_the_digest_of_their_weights(trained, tmp_path):
    path = save_checkpoint(trained, tmp_path / "cgn.pt")
    data = torch.load(path, weights_only=True)
    assert data["sha256"] == checkpoint.tensor_digest(trained.state_dict()) and len(data["sha256"]) == 64
    _rewrite(path, lambda d: d.pop("sha256"), digest=False)  # a file from before the digest still loads
    assert ContactGraspNet.from_checkpoint(path).config == trained.config


@pytest.mark.parametrize("flip", [0, 1, 7])
def test_a_flipped_bit_in_the_weights_is_refused(trained, tmp_path, flip):
    path = save_checkpoint(trained, tmp_path / "cgn.pt")

    def flip_bit(d):
        w = d["state_dict"]["score_head.out.weight"]
        bits = w.view(torch.int32)
        bits.view(-1)[flip] ^= 1 << (flip % 23)  # a low mantissa bit: the value stays finite and close
    _rewrite(path, flip_bit, digest=False)
    with pytest.raises(CheckpointError, match=r"cgn\.pt: the weights do not match the file's sha256"):
        ContactGraspNet.from_checkpoint(path)


def test_wrong_dtype_and_sparse_weights_are_refused(trained, tmp_path):
    key = "score_head.out.weight"
    path = save_checkpoint(trained, tmp_path / "cgn.pt")
    _rewrite(path, lambda d: d["state_dict"].update({key: d["state_dict"][key].to(torch.int64)}))
    with pytest.raises(CheckpointError, match=rf"weight '{key}' is torch.int64, the network needs torch.float32"):
        ContactGraspNet.from_checkpoint(path)
    save_checkpoint(trained, path)
    _rewrite(path, lambda d: d["state_dict"].update({key: d["state_dict"][key].to(torch.bool)}), digest=False)
    with pytest.raises(CheckpointError, match="sha256|torch.bool"):
        ContactGraspNet.from_checkpoint(path)
    save_checkpoint(trained, path)
    _rewrite(path, lambda d: d["state_dict"].update({key: d["state_dict"][key].to_sparse()}), digest=False)
    with pytest.raises(CheckpointError, match=rf"weight '{key}' is a torch.sparse_coo tensor, expected a dense one"):
        ContactGraspNet.from_checkpoint(path)


def test_a_pickled_payload_runs_nothing_and_is_refused(trained, tmp_path, pickled_payload):
    payload, marker = pickled_payload
    path = save_checkpoint(trained, tmp_path / "cgn.pt")
    data = torch.load(path, weights_only=True)
    data["metadata"]["x"] = payload
    torch.save(data, path)
    with pytest.raises(CheckpointError, match=r"cgn\.pt: not a readable checkpoint"):
        ContactGraspNet.from_checkpoint(path)
    assert not marker.exists()


@pytest.mark.parametrize("mutate, message", [
    (lambda c: c.update(n_points=10**12), r"config.n_points: expected an integer in \[1, 1000000\], got 1000000000000"),
    (lambda c: c["set_abstraction"][0]["mlps"][0].__setitem__(0, -4), r"config.set_abstraction\[0\].mlps: .* got -4"),
    (lambda c: c.update(head_hidden=1.5), r"config.head_hidden: expected an integer .* got 1.5"),
    (lambda c: c.update(head_hidden=True), r"config.head_hidden: expected an integer .* got True"),
    (lambda c: c["set_abstraction"][1]["radii"].__setitem__(0, float("nan")), r"config.set_abstraction\[1\].radii: expected a radius .* got nan"),
    (lambda c: c.update(head_dropout=float("inf")), r"config.head_dropout: expected a number in \[0, 1\), got inf"),
    (lambda c: c.update(global_mlp="abc"), r"config.global_mlp: expected a list, got 'abc'"),
])
def test_absurd_configs_are_clean_errors(trained, tmp_path, mutate, message):
    path = save_checkpoint(trained, tmp_path / "cgn.pt")

    def change(d):
        d["config"] = {k: ([dict(level, radii=list(level["radii"]), mlps=[list(m) for m in level["mlps"]])
                            for level in v] if k == "set_abstraction" else v) for k, v in d["config"].items()}
        mutate(d["config"])
    _rewrite(path, change)
    with pytest.raises(CheckpointError, match=rf"cgn\.pt: invalid 'config': {message}"):
        ContactGraspNet.from_checkpoint(path)

"""grasping.carry_settings: the inference settings a checkpoint carries, written and read back."""
import json

import pytest

from grasping import carry_settings as S
from grasping.contact_graspnet.checkpoint import read_checkpoint, save_checkpoint
from grasping.contact_graspnet.inference import ContactGraspNetGenerator
from grasping.contact_graspnet.model import ContactGraspNet
from grasping.contact_graspnet.settings import InferenceConfig


def test_given_settings_are_written_and_the_others_kept(tmp_path, small_config, capsys):
    net = ContactGraspNet(small_config())
    path = save_checkpoint(net, tmp_path / "net.pt", {"step": 3, "inference": {"score_threshold": 0.1,
                                                                              "fallback_threshold": 0.05}})
    assert S.main([str(path), "--local-regions", "--width-quantile", "0.9", "--norm-statistics", "view"]) == 0
    assert json.loads(capsys.readouterr().out)["width_quantile"] == 0.9
    meta = read_checkpoint(path)["metadata"]   # re-signed: the digest still verifies
    assert meta["step"] == 3
    assert meta["inference"] == {**InferenceConfig().to_dict(), "score_threshold": 0.1, "fallback_threshold": 0.05,
                                 "local_regions": True, "width_quantile": 0.9, "norm_statistics": "view"}
    gen = ContactGraspNetGenerator.from_checkpoint(path)
    assert (gen.config.local_regions, gen.config.width_quantile, gen.config.score_threshold) == (True, 0.9, 0.1)
    before = path.read_bytes()
    assert S.main([str(path)]) == 0            # no options: shows what it carries, writes nothing
    assert json.loads(capsys.readouterr().out)["local_regions"] is True and path.read_bytes() == before


def test_bad_values_name_the_file_and_the_field(tmp_path, small_config):
    path = save_checkpoint(ContactGraspNet(small_config()), tmp_path / "net.pt")
    before = path.read_bytes()
    with pytest.raises(SystemExit, match=r"net.pt: width_quantile: .*got 1.5"):
        S.main([str(path), "--width-quantile", "1.5"])
    with pytest.raises(SystemExit, match=r"net.pt: .*fallback_threshold"):
        S.main([str(path), "--score-threshold", "0.01", "--fallback-threshold", "0.5"])
    with pytest.raises(SystemExit, match="missing.pt"):
        S.main([str(tmp_path / "missing.pt")])
    assert path.read_bytes() == before

"""Calibrated score thresholds: measured on views, stored in the checkpoint, used by the generator."""
import numpy as np
import pytest

from grasping import calibrate as C
from grasping.contact_graspnet.checkpoint import read_checkpoint, save_checkpoint
from grasping.contact_graspnet.inference import ContactGraspNetGenerator
from grasping.contact_graspnet.model import ContactGraspNet
from grasping.contact_graspnet.settings import InferenceConfig
from grasping.data.tiny import make_tiny_dataset


def test_thresholds_keep_the_asked_shares():
    scores = np.random.default_rng(0).random(100000) ** 3
    hi, lo = C.thresholds(scores, (0.05, 0.10))
    assert (scores >= hi).mean() == pytest.approx(0.05, abs=1e-3) and (scores >= lo).mean() == pytest.approx(0.10, abs=1e-3)
    assert lo <= hi
    with pytest.raises(ValueError, match="keep"):
        C.thresholds(scores, (0.2, 0.1))
    with pytest.raises(ValueError, match="scores"):
        C.thresholds(np.array([0.1, np.nan]))


def test_calibrate_writes_thresholds_the_generator_uses(tmp_path, small_config, randomise_batch_norm):
    data = make_tiny_dataset(tmp_path / "ds", tmp_path / "cache", n_objects=6, n_scenes=1, n_views=2, n_store=3000)
    net = ContactGraspNet(small_config())
    randomise_batch_norm(net)
    path = save_checkpoint(net, tmp_path / "net.pt", {"step": 7})
    found = C.calibrate(path, data, views=2)
    scores = C.output_scores(ContactGraspNet.from_checkpoint(path), data, views=2)
    assert (scores >= found["score_threshold"]).mean() == pytest.approx(C.KEEP[0], abs=0.01)
    meta = read_checkpoint(path)["metadata"]  # re-signed: the digest still verifies
    assert meta["step"] == 7 and meta["calibration"]["views"] == 2
    assert meta["inference"] == {**InferenceConfig().to_dict(), **found}  # every setting, these two calibrated
    gen = ContactGraspNetGenerator.from_checkpoint(path)
    assert (gen.config.score_threshold, gen.config.fallback_threshold) == (found["score_threshold"],
                                                                           found["fallback_threshold"])
    mine = ContactGraspNetGenerator.from_checkpoint(path, score_threshold=0.95)  # one replaced, the other kept
    assert (mine.config.score_threshold, mine.config.fallback_threshold) == (0.95, found["fallback_threshold"])
    with pytest.raises(ValueError, match=r"fallback_threshold: expected <= score_threshold \(0.01\)"):
        ContactGraspNetGenerator.from_checkpoint(path, score_threshold=0.01)
    C.calibrate(path, data, views=2, norm_statistics="view")  # calibrated with, and then carrying, view statistics
    view = ContactGraspNetGenerator.from_checkpoint(path).config
    assert view.norm_statistics == "view"
    scores = C.output_scores(ContactGraspNet.from_checkpoint(path), data, views=2, statistics="view")
    assert (scores >= view.score_threshold).mean() == pytest.approx(C.KEEP[0], abs=0.01)
    assert view.score_threshold != found["score_threshold"]
    plain = save_checkpoint(net, tmp_path / "plain.pt")
    assert ContactGraspNetGenerator.from_checkpoint(plain).config == InferenceConfig()  # explicit defaults

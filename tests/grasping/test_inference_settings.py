"""Contact-GraspNet's inference settings: one dataclass, carried by checkpoints, overridden field by field."""
import argparse
import dataclasses
import math
import subprocess
import sys

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from grasping.contact_graspnet.settings import (InferenceConfig, InferenceOverrides, add_inference_arguments,
                                                checkpoint_inference, inference_arguments)

FIELDS = [f.name for f in dataclasses.fields(InferenceConfig)]


def test_overrides_have_every_setting_and_only_given_ones_count():
    assert [f.name for f in dataclasses.fields(InferenceOverrides)] == FIELDS
    assert InferenceOverrides().given() == {}
    assert InferenceOverrides(keep_best=0, refine_widths=False).given() == {"keep_best": 0, "refine_widths": False}
    base = InferenceConfig(score_threshold=0.05, fallback_threshold=0.04)
    assert InferenceConfig.from_dict({"keep_best": 0}, base=base) == dataclasses.replace(base, keep_best=0)


def test_network_alone_turns_every_later_step_off_and_keeps_the_thresholds():
    c = InferenceConfig(score_threshold=0.05, fallback_threshold=0.04, local_regions=True, width_quantile=0.9,
                        forward_passes=8).network_alone()
    assert (c.forward_passes, c.keep_best, c.refine_widths, c.cloud_check, c.top_down_weight, c.reorient_deg,
            c.level_deg, c.seat_depth) == (1, 0, False, False, 0.0, 0.0, 0.0, 0.0)
    assert (c.score_threshold, c.fallback_threshold, c.local_regions, c.width_quantile) == (0.05, 0.04, True, 0.9)


def test_a_checkpoint_without_settings_runs_the_defaults_and_unknown_ones_are_refused():
    assert checkpoint_inference({"step": 3}) == InferenceConfig()
    assert checkpoint_inference({"inference": {"keep_best": 2}}).keep_best == 2
    with pytest.raises(ValueError, match=r"net.pt: inference.colour: not an inference setting"):
        checkpoint_inference({"inference": {"colour": 1}}, where="net.pt: inference.")
    with pytest.raises(ValueError, match="expected a mapping"):
        InferenceConfig.from_dict([1, 2])


@pytest.mark.parametrize("name, value, message", [
    ("forward_passes", 0, "forward_passes: expected >= 1 and <= 64, got 0"),
    ("forward_passes", 2.0, "forward_passes: expected an integer, got 2.0"),
    ("seat_depth", math.nan, "seat_depth: expected a finite number, got nan"),
    ("seat_depth", "0.01", "seat_depth: expected a finite number, got '0.01'"),
    ("top_down_weight", True, "top_down_weight: expected a finite number, got True"),
    ("cloud_check", 1, "cloud_check: expected true or false, got 1"),
    ("region_edge", [0.3], r"region_edge: expected \[min, max\] in m"),
    ("region_edge", [0.0, 0.3], r"region_edge\[0\]: expected > 0 and <= 5 m, got 0.0"),
    ("width_quantile", 1.0, "width_quantile: expected null or > 0 and < 1, got 1.0"),
    ("precision", "fp8", "precision: expected one of auto, float32, bfloat16, got 'fp8'"),
    ("norm_statistics", "batch", "norm_statistics: expected one of running, view, got 'batch'"),
    ("fallback_threshold", 0.5, r"fallback_threshold: expected <= score_threshold \(0.23\), got 0.5"),
])
def test_bad_settings_are_one_line_errors_naming_the_setting(name, value, message):
    with pytest.raises(ValueError, match=message) as err:
        InferenceConfig.from_dict({name: value}, where="grasp_generator.inference.")
    assert str(err.value).startswith(f"grasp_generator.inference.{name}") and "\n" not in str(err.value)


@settings(max_examples=60, deadline=None)
@given(name=st.sampled_from(FIELDS), value=st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                                                       st.integers(-10**7, 10**7), st.booleans(), st.text(max_size=4),
                                                       st.none()))
def test_any_value_is_accepted_as_a_valid_setting_or_refused_by_name(name, value):
    try:
        c = InferenceConfig.from_dict({name: value})
    except ValueError as e:
        key = str(e).split(":")[0]
        assert key.split("[")[0] in FIELDS and name in str(e) and "\n" not in str(e)  # names it (or its pair)
        return
    kept = getattr(c, name)  # accepted: it is what the field says it holds
    hint = type(getattr(InferenceConfig(), name))
    if name == "width_quantile":
        assert kept is None or 0 < kept < 1
    else:
        assert isinstance(kept, hint) or (hint is float and isinstance(kept, int) and not isinstance(kept, bool))
    if isinstance(kept, float):
        assert math.isfinite(kept)


def test_every_setting_is_a_command_line_option():
    parser = argparse.ArgumentParser()
    add_inference_arguments(parser)
    assert inference_arguments(parser.parse_args([])) == {}  # unset: the checkpoint's
    given = inference_arguments(parser.parse_args(["--forward-passes", "8", "--no-cloud-check", "--local-regions",
                                                   "--region-edge", "0.2", "0.4", "--width-quantile", "0.9",
                                                   "--precision", "float32", "--reorient-deg", "0"]))
    assert given == {"forward_passes": 8, "cloud_check": False, "local_regions": True, "region_edge": [0.2, 0.4],
                     "width_quantile": 0.9, "precision": "float32", "reorient_deg": 0.0}
    InferenceConfig.from_dict(given)
    options = {a.dest for a in parser._actions} - {"help"}
    assert options == {f"inference_{name}" for name in FIELDS}


def test_reading_the_settings_does_not_load_torch():
    code = ("import sys; import grasping.contact_graspnet.settings, pickplace.scenario; "
            "sys.exit('torch' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0

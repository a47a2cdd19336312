"""Depth images -> clouds (grasping.camera) and the answer document (grasping.api)."""

import base64
import io
import json
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from grasping import synthetic as sy
from grasping.api import (PredictOptions, checked_options, document, grasps_from_document, make_generator,
                          predict_bytes, predict_depth)
from grasping.camera import (InputError, Intrinsics, decode_depth, decode_mask, decode_rgb, depth_to_cloud,
                             encode_depth_png, encode_png, read_intrinsics)
from grasping.draw import outline_G, write_html


def _scene(resolution=(160, 120)):
    X_WC = sy.look_at(np.array([-0.45, 0.0, 0.5]), np.zeros(3))
    depth, labels, K = sy.depth_image(sy.table_top_primitives()[:2], X_WC, resolution=resolution)
    return depth, np.where(labels >= 2, labels - 1, 0), K, X_WC


def test_depth_image_back_projects_to_the_ray_cast_cloud():
    X_WC = sy.look_at(np.array([-0.5, 0.0, 0.6]), np.zeros(3))
    depth, labels, K = sy.depth_image(sy.table_top_primitives(), X_WC, resolution=(320, 240))
    cloud = sy.render(sy.table_top_primitives(), X_WC, resolution=(320, 240))
    got = depth_to_cloud(depth, Intrinsics(**K), labels)
    assert got.points_C.shape == cloud.points_C.shape
    np.testing.assert_allclose(got.points_C, cloud.points_C, atol=1e-12)
    # labels 1 = table, k + 1 = primitive k: ids > 0 become segments, the rest -1
    np.testing.assert_array_equal(got.segments, cloud.segments + 1)


@settings(max_examples=60, deadline=None)
@given(fx=st.floats(50, 2000), fy=st.floats(50, 2000), cx=st.floats(0, 64), cy=st.floats(0, 48),
       seed=st.integers(0, 2**16))
def test_back_projected_points_reproject_onto_their_pixels(fx, fy, cx, cy, seed):
    rng = np.random.default_rng(seed)
    depth = np.where(rng.random((48, 64)) < 0.2, 0.0, rng.uniform(0.2, 3.0, (48, 64)))
    K = Intrinsics(fx, fy, cx, cy)
    cloud = depth_to_cloud(depth, K)
    assert len(cloud.points_C) == int((depth > 0).sum())
    p = cloud.points_C
    uv = np.column_stack([fx * p[:, 0] / p[:, 2] + cx, fy * p[:, 1] / p[:, 2] + cy])
    np.testing.assert_allclose(uv, cloud.pixels[:, ::-1], atol=1e-6)
    np.testing.assert_allclose(p[:, 2], depth[cloud.pixels[:, 0], cloud.pixels[:, 1]])


def test_png_depth_is_millimetres_and_round_trips():
    depth, mask, _, _ = _scene()
    decoded = decode_depth(encode_depth_png(depth))
    assert np.abs(decoded - depth).max() <= 0.0005 + 1e-12
    assert ((decoded > 0) == (depth > 0)).all()
    # a scale of 0.0001 (RealSense D405's 0.1 mm units) divides the values accordingly
    np.testing.assert_allclose(decode_depth(encode_depth_png(depth, 0.0001), 0.0001), depth, atol=0.00005 + 1e-12)
    np.testing.assert_array_equal(decode_mask(encode_png(mask.astype(np.uint16)), depth.shape), mask)


@pytest.mark.parametrize("data, message", [
    (np.full((4, 4), np.nan, np.float32), "NaN or inf"),
    (np.array([[1.0, np.inf], [0.5, 0.5]]), "NaN or inf"),
    (np.array([[1.0, -0.2], [0.5, 0.5]]), "negative depth"),
    (np.zeros((4, 4), np.float32), "no pixel has a depth"),
    (np.full((4, 4), 800.0), "check depth_scale"),
    (np.ones((4, 4, 2)), "single-channel"),
    (np.ones((4, 4), np.int8), "dtype int8"),
])
def test_bad_depth_arrays_are_refused_naming_the_field(data, message):
    buffer = io.BytesIO()
    np.save(buffer, data)
    with pytest.raises(InputError, match=message) as info:
        decode_depth(buffer.getvalue())
    assert info.value.field == "depth" and "\n" not in str(info.value)


def test_depth_files_that_are_not_depth_images_are_refused():
    rgb = io.BytesIO()
    Image.fromarray(np.zeros((4, 4, 3), np.uint8)).save(rgb, format="PNG")
    png16 = encode_depth_png(np.ones((8, 8)))
    pickled = io.BytesIO()
    np.save(pickled, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    for data, message in [(rgb.getvalue(), "single-channel"), (png16[: len(png16) // 2], "truncated"),
                          (b"not an image", "not a PNG"), (b"", "empty"), (pickled.getvalue(), "not a readable .npy")]:
        with pytest.raises(InputError, match=message):
            decode_depth(data)
    big = io.BytesIO()
    Image.fromarray(np.zeros((1, 5000), np.uint16)).save(big, format="PNG")
    with pytest.raises(InputError, match="at most 4096"):
        decode_depth(big.getvalue())


def test_intrinsics_forms_and_errors(tmp_path):
    K = Intrinsics.from_dict({"K": [[600, 0, 320], [0, 610, 240], [0, 0, 1]], "width": 640, "height": 480})
    assert (K.fx, K.fy, K.cx, K.cy) == (600.0, 610.0, 320.0, 240.0)
    assert Intrinsics.from_dict({"K": [600, 0, 320, 0, 610, 240, 0, 0, 1]}) == Intrinsics(600, 610, 320, 240)
    cases = [({"fx": -615, "fy": 615, "cx": 1, "cy": 1}, "intrinsics.fx"),
             ({"fx": float("nan"), "fy": 615, "cx": 1, "cy": 1}, "intrinsics.fx"),
             ({"fx": 615, "fy": "615", "cx": 1, "cy": 1}, "intrinsics.fy"),
             ({"fx": 615, "fy": 615, "cx": True, "cy": 1}, "intrinsics.cx"),
             ({"fx": 615, "fy": 615, "cx": 1}, "intrinsics.cy"),
             ({"fx": 615, "fy": 615, "cx": 1, "cy": 1, "f": 2}, "intrinsics.f"),
             ({"K": [[1, 0.5, 1], [0, 1, 1], [0, 0, 1]]}, "intrinsics.K"),
             ({"K": [[1, 0, 1], [0, 1, 1]]}, "intrinsics.K"),
             ({"K": [[1, 0, 1], [0, 1, 1], [0, 0, 1]], "fx": 3}, "intrinsics.K"),
             ({"fx": 615, "fy": 615, "cx": 1, "cy": 1, "width": 0}, "intrinsics.width"),
             ([1, 2, 3], "intrinsics")]
    for data, field in cases:
        with pytest.raises(InputError) as info:
            Intrinsics.from_dict(data)
        assert info.value.field == field, (data, str(info.value))
    with pytest.raises(InputError, match="image is 160x120 pixels, the intrinsics say 640x480"):
        Intrinsics(600, 600, 320, 240, 640, 480).check_image((120, 160))
    path = tmp_path / "K.json"
    path.write_text("{not json")
    with pytest.raises(InputError) as info:
        read_intrinsics(path)
    assert info.value.field == str(path)


def test_mask_and_rgb_must_match_the_depth_image():
    with pytest.raises(InputError, match="mask is 3x2 pixels, the depth image 4x4"):
        decode_mask(encode_png(np.zeros((2, 3), np.uint8)), (4, 4))
    buffer = io.BytesIO()
    np.save(buffer, np.zeros((4, 4), np.float32))
    with pytest.raises(InputError, match="integer object ids"):
        decode_mask(buffer.getvalue(), (4, 4))
    with pytest.raises(InputError, match="rgb"):
        decode_rgb(encode_png(np.zeros((2, 2, 3), np.uint8)), (4, 4))
    assert decode_rgb(encode_png(np.full((4, 4, 3), 7, np.uint8)), (4, 4)).shape == (4, 4, 3)


def test_options_are_checked_strictly_naming_the_key():
    assert checked_options('{"seed": 3, "depth_range": [0.2, 1.5]}').depth_range == [0.2, 1.5]
    cases = {'{"seed": "3"}': "options.seed", '{"seed": -1}': "options.seed", '{"max_grasps": 0}': "options.max_grasps",
             '{"depth_scale": NaN}': "options.depth_scale", '{"depth_range": [2, 1]}': "options.depth_range",
             '{"up_C": [0, 0, 0]}': "options.up_C", '{"X_BC": [[1, 0], [0, 1]]}': "options.X_BC",
             '{"X_BC": [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}': "options.X_BC",
             '{"colour": 1}': "options.colour", '{"local_regions": "yes"}': "options.local_regions"}
    for text, field in cases.items():
        with pytest.raises(InputError) as info:
            checked_options(text)
        assert info.value.field == field, (text, str(info.value))


def test_document_carries_base_frame_poses_and_round_trips():
    depth, mask, K, X_WC = _scene()
    generator, model = make_generator("antipodal")
    out = predict_depth(generator, depth, Intrinsics(**K), mask, options=PredictOptions(max_grasps=7, X_BC=X_WC.tolist()))
    assert 0 < len(out.grasps) <= 7 and set(out.grasps.segment_ids) <= {1, 2}
    doc = json.loads(json.dumps(document(out, "antipodal", model)))
    assert doc["schema"] == "grasping.grasps/1" and doc["n_segments"] == 2
    from grasping.service import GraspsResponse  # the OpenAPI page's schema is the document's

    assert GraspsResponse.model_validate(doc).model_dump(by_alias=True)["grasps"][0]["X_CG"] == doc["grasps"][0]["X_CG"]
    back = grasps_from_document(doc)
    np.testing.assert_array_equal(back.X, out.grasps.X)
    np.testing.assert_array_equal(back.scores, out.grasps.scores)
    in_B = out.grasps.transformed(X_WC, "B")
    np.testing.assert_allclose(np.array([g["X_BG"] for g in doc["grasps"]]), in_B.X, atol=1e-12)
    assert all(abs(g["opening"] - min(g["width"] + 0.01, 0.08)) < 1e-12 for g in doc["grasps"])
    # up = the base frame's +z: grasps from above (approach along -z of B) come first for the baseline
    assert in_B.X[0, 2, 2] < -0.5


def test_predict_bytes_matches_predict_on_arrays():
    depth, mask, K, _ = _scene()
    generator, _ = make_generator("contact_graspnet")
    png = encode_depth_png(depth)
    a = predict_bytes(generator, png, Intrinsics(**K), encode_png(mask.astype(np.uint8)), options=PredictOptions(seed=2))
    b = predict_depth(generator, decode_depth(png), Intrinsics(**K), mask, options=PredictOptions(seed=2))
    assert len(a.grasps) > 0
    np.testing.assert_array_equal(a.grasps.X, b.grasps.X)
    assert set(a.timing_s) == {"decode", "predict"}
    with pytest.raises(InputError, match="needs a mask") as info:
        predict_depth(generator, depth, Intrinsics(**K), None, options=PredictOptions(local_regions=True))
    assert info.value.field == "options.local_regions"


def test_make_generator_names_what_is_wrong():
    for spec, message in [("nonsense", "expected one of"), ("no_such_module_xyz:G", "cannot import"),
                          ("grasping.api:NoSuchThing", "has no attribute"), ("grasping.api:PredictOptions", "no predict")]:
        with pytest.raises(InputError, match=message):
            make_generator(spec)
    generator, model = make_generator("grasping.antipodal:AntipodalGenerator")
    assert callable(generator.predict) and model is None
    _, model = make_generator("contact_graspnet")
    assert len(model["sha256"]) == 64 and model["config"]["n_points"] == 8192


def test_html_page_shows_cloud_and_grasps(tmp_path):
    depth, mask, K, _ = _scene()
    generator, _ = make_generator("antipodal")
    out = predict_depth(generator, depth, Intrinsics(**K), mask)
    page = write_html(tmp_path / "g.html", out.cloud.points_C, out.grasps, segments=out.cloud.segments, count=5)
    text = page.read_text()
    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", text)
    commands = b"".join(base64.b64decode(b) for b in blobs)
    assert b"/grasps/candidates/004" in commands and b"/grasps/cloud" in commands
    assert b"/grasps/candidates/005" not in commands and "localhost:" not in text
    start, end = outline_G(0.05)
    assert np.isclose(np.ptp(np.r_[start, end][:, 1]), 0.05)

"""`pickplace run --record` writes a Meshcat playback that renders in a real (headless) browser."""
import numpy as np
import pytest
from PIL import Image
from pydrake.geometry import Meshcat

from pickplace.cli import main


@pytest.fixture(scope="module")
def recording(demo_path, tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "demo.html"
    assert main(["run", str(demo_path), "--duration", "0.3", "--record", str(path), "--quiet"]) == 0
    return path


def test_recording_is_a_self_contained_animation(recording, playback_commands):
    html = recording.read_text()
    assert len(html) > 1_000_000  # meshes and textures are inlined
    commands = playback_commands(html)
    animations = [c for c in commands if c["type"] == "set_animation"]
    assert len(animations) == 1
    drawn = {c["path"] for c in commands if c["type"] == "set_object"}
    for name in ("panda", "table", "bin", "mug", "cracker_box", "apple"):
        assert any(p.startswith(f"/drake/illustration/{name}") for p in drawn), name
    # 0.3 s at 30 frames/s: about 10 keyframes per animated track, for many tracks.
    tracks = [t for a in animations[0]["animations"] for t in a["clip"]["tracks"]]
    assert len(tracks) >= 9 and sum(len(t["keys"]) for t in tracks) >= 9 * 10
    # Self-contained: nothing is fetched from a server.
    assert "src=\"http" not in html and "localhost:" not in html


def screenshot(chromium, html_path, png_path):
    chromium(f"--screenshot={png_path}", f"file://{html_path}")
    return np.asarray(Image.open(png_path).convert("RGB"), dtype=float)


def test_playback_renders_the_scene_in_chromium(recording, chromium, tmp_path):
    empty = tmp_path / "empty.html"
    empty.write_text(Meshcat().StaticHtml())  # the same viewer page with nothing in it
    scene = screenshot(chromium, recording, tmp_path / "scene.png")
    blank = screenshot(chromium, empty, tmp_path / "empty.png")
    assert scene.shape == blank.shape
    changed = np.abs(scene - blank).max(axis=2) > 30
    assert changed.mean() > 0.05, f"only {changed.mean():.1%} of the pixels show the scene"
    # The viewer drew something with structure (not a uniform page): many distinct colours.
    assert len(np.unique(scene.reshape(-1, 3) // 16, axis=0)) > 30

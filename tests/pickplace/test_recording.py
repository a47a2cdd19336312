"""`pickplace run --record` writes a Meshcat playback that renders in a real (headless) browser."""
import base64
import os
import re
import shutil
import subprocess

import numpy as np
import pytest
from PIL import Image
from pydrake.geometry import Meshcat

from pickplace.cli import main

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def recording(demo_path, tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "demo.html"
    assert main(["run", str(demo_path), "--duration", "0.3", "--record", str(path), "--quiet"]) == 0
    return path


def embedded_commands(html: str) -> bytes:
    """The Meshcat commands that the page replays: msgpack blobs inlined as base64 data URLs."""
    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html)
    return b"".join(base64.b64decode(b) for b in blobs)


def test_recording_is_a_self_contained_animation(recording):
    html = recording.read_text()
    assert len(html) > 1_000_000  # meshes and textures are inlined
    commands = embedded_commands(html)
    assert commands.count(b"set_animation") == 1
    for name in ("panda", "table", "bin", "mug", "cracker_box", "apple"):
        assert f"/drake/illustration/{name}".encode() in commands, name
    # 0.3 s at 30 frames/s: about 10 keyframes per animated track, for many tracks.
    animation = commands[commands.index(b"set_animation"):]
    assert animation.count(b"\xa4time") >= 9 * 10
    # Self-contained: nothing is fetched from a server.
    assert "src=\"http" not in html and "localhost:" not in html


def screenshot(html_path, png_path, user_dir):
    # WebGL through ANGLE's SwiftShader backend: "--use-gl=swiftshader" hangs Debian's Chromium 156.0.8078.149.
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
           "--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update",
           "--disable-sync", f"--user-data-dir={user_dir}", "--window-size=960,720",
           "--virtual-time-budget=8000", f"--screenshot={png_path}", f"file://{html_path}"]
    subprocess.run(cmd, check=True, capture_output=True, timeout=180)
    return np.asarray(Image.open(png_path).convert("RGB"), dtype=float)


@pytest.mark.skipif(CHROMIUM is None and not os.environ.get("CI"),
                    reason="Debian's chromium is not installed (make test installs it when run as root)")
def test_playback_renders_the_scene_in_chromium(recording, tmp_path):
    assert CHROMIUM is not None, "CI must have chromium (.ci/run installs it)"
    empty = tmp_path / "empty.html"
    empty.write_text(Meshcat().StaticHtml())  # the same viewer page with nothing in it
    scene = screenshot(recording, tmp_path / "scene.png", tmp_path / "profile_scene")
    blank = screenshot(empty, tmp_path / "empty.png", tmp_path / "profile_empty")
    assert scene.shape == blank.shape
    changed = np.abs(scene - blank).max(axis=2) > 30
    assert changed.mean() > 0.05, f"only {changed.mean():.1%} of the pixels show the scene"
    # The viewer drew something with structure (not a uniform page): many distinct colours.
    assert len(np.unique(scene.reshape(-1, 3) // 16, axis=0)) > 30

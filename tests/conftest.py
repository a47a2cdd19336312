"""Shared fixtures: paths, the demo scenario, headless Chromium."""
import os
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def repo() -> Path:
    return REPO


@pytest.fixture(scope="session")
def demo_path() -> Path:
    return REPO / "scenarios" / "demo.yaml"


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="session")
def chromium(tmp_path_factory):
    """``run(*args)``: Debian's headless Chromium (WebGL through ANGLE's SwiftShader) on the given page and
    options, returns the finished process; skipped where Chromium is not installed, except in CI."""
    if CHROMIUM is None:
        if os.environ.get("CI"):
            pytest.fail("CI must have chromium (.ci/run installs it)")
        pytest.skip("Debian's chromium is not installed (make test installs it when run as root)")

    def run(*args: str, timeout: float = 180) -> subprocess.CompletedProcess:
        # "--use-gl=swiftshader" hangs Debian's Chromium 156.0.8078.149: ANGLE's SwiftShader backend instead.
        profile = tmp_path_factory.mktemp("chromium_profile")
        cmd = [CHROMIUM, "--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
               "--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update",
               "--disable-sync", f"--user-data-dir={profile}", "--window-size=960,720", "--virtual-time-budget=8000",
               *args]
        return subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=timeout)

    return run


@pytest.fixture(scope="session")
def playback_commands():
    """``decode(html) -> list[dict]``: the Meshcat commands a saved playback replays (msgpack blobs inlined as
    base64 data URLs, beside the meshes and textures it inlines the same way), in order."""
    import base64
    import re

    import msgpack

    def decode(html: str) -> list[dict]:
        commands = []
        for blob in re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html):
            try:
                command = msgpack.unpackb(base64.b64decode(blob), raw=False, strict_map_key=False)
            except (ValueError, msgpack.UnpackException):  # an asset (mesh, texture), not a command
                continue
            if isinstance(command, dict) and "type" in command:
                commands.append(command)
        return commands

    return decode

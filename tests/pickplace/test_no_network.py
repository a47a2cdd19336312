"""Nothing is downloaded: package://drake_models resolves to the vendored models/.

Drake downloads `drake_models` on first use through a helper process. The station
is built inside an empty network namespace (`unshare --net`) while `strace`
records every connect() and execve(): no internet socket may be opened and no
downloader started. A control run resolving the same URL without the vendored
package shows that the probe does see Drake's download attempt.
(DRAKE_ALLOW_NETWORK=none cannot be used: Drake 1.51 then refuses to construct
any Parser, since its default package map holds the remote drake_models.)
"""
import os
import re
import shutil
import subprocess
import sys
import textwrap

import pytest

from pickplace.objects import MODELS_DIR

SCRIPT = textwrap.dedent("""
    import sys
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant
    from pickplace.scenario import PANDA_URDF, load_scenario
    from pickplace.station import make_station

    if sys.argv[1] == "station":
        station = make_station(load_scenario(sys.argv[2]))
        station.diagram.GetOutputPort("camera0.depth_image").Eval(station.diagram.CreateDefaultContext())
        print("bodies", station.plant.num_bodies())
    else:  # control: the same URL without the vendored package
        Parser(MultibodyPlant(0.0)).AddModels(url=PANDA_URDF)
""")

TOOLS = shutil.which("unshare") and shutil.which("strace")
pytestmark = pytest.mark.skipif(not TOOLS and not os.environ.get("CI"),
                                reason="needs unshare and strace (make test installs strace as root)")


def traced_run(tmp_path, *args):
    log = tmp_path / "strace.log"
    env = dict(os.environ, HOME=str(tmp_path), XDG_CACHE_HOME=str(tmp_path / "cache"))
    result = subprocess.run(["unshare", "--net", "strace", "-f", "-qq", "-s", "512", "-e", "trace=connect,execve",
                             "-o", str(log), sys.executable, "-c", SCRIPT, *args],
                            env=env, capture_output=True, text=True, timeout=300)
    trace = log.read_text()
    inet = [line for line in trace.splitlines() if "connect(" in line and re.search(r"AF_INET6?\b", line)]
    downloads = [line for line in trace.splitlines() if "execve(" in line and "package_downloader" in line]
    return result, inet, downloads


def test_station_builds_and_renders_without_network(demo_path, tmp_path):
    assert TOOLS, "CI must provide unshare and strace"
    result, inet, downloads = traced_run(tmp_path, "station", str(demo_path))
    assert result.returncode == 0, result.stderr[-2000:]
    assert int(result.stdout.split("bodies")[1]) > 12
    assert inet == [], inet[:3]
    assert downloads == [], downloads[:3]


def test_control_the_probe_sees_drakes_download_attempt(tmp_path):
    assert TOOLS, "CI must provide unshare and strace"
    result, inet, downloads = traced_run(tmp_path, "control")
    assert result.returncode != 0
    assert downloads, "Drake's package downloader should have been started"
    assert inet, "the downloader should have tried to connect"


def test_package_map_points_into_the_repository():
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    from pickplace.station import add_model_packages

    parser = Parser(MultibodyPlant(0.0))
    add_model_packages(parser)
    assert parser.package_map().GetPath("drake_models") == str(MODELS_DIR)
    assert (MODELS_DIR / "franka_description" / "LICENSE").is_file()

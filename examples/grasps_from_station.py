"""Grasps for the simulated station's camera, the way a real robot gets them from the grasp service.

1. Renders the scenario's camera (pickplace station) and saves what a RealSense driver would give:
   ``depth.png`` (16-bit, millimetres, 0 = no return), ``rgb.png``, ``mask.png`` (0 = background, object k
   = k + 1 in the scenario's object order), ``intrinsics.json`` and ``X_BC.json`` (the camera in the robot's
   base frame B, here Drake's world frame, whose origin is the Panda's base).
2. Sends them to a running service (``grasping serve``) and writes ``grasps.json`` and ``grasps.html``
   (the cloud and the best grasps; open it in a browser).

    grasping serve &                                   # in another terminal
    python examples/grasps_from_station.py scenarios/demo.yaml --out out/station_grasps

The same files work with the CLI (``grasping predict out/station_grasps/depth.png --intrinsics ...``) and
with curl (README, "Grasps for a real camera").
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def save_camera_files(scenario_path: str | Path, out: str | Path, camera: str | None = None) -> dict[str, Path]:
    """Render ``camera`` (default: the first) of the scenario at its initial state and save the files (above)."""
    from grasping.camera import encode_depth_png, encode_png
    from pickplace.perception import object_labels
    from pickplace.scenario import load_scenario
    from pickplace.simulation import hold_initial_configuration
    from pickplace.station import make_station

    scenario = load_scenario(scenario_path)
    station = make_station(scenario)
    context = station.diagram.CreateDefaultContext()
    hold_initial_configuration(station, context)
    name = camera or station.camera_names[0]
    port = station.diagram.GetOutputPort
    depth = np.array(port(f"{name}.depth_image").Eval(context).data[:, :, 0], dtype=np.float64)
    depth[~np.isfinite(depth)] = 0.0  # Drake marks pixels beyond the camera's range with inf; drivers give 0
    labels = np.array(port(f"{name}.label_image").Eval(context).data[:, :, 0])
    rgb = np.array(port(f"{name}.rgb_image").Eval(context).data[:, :, :3], dtype=np.uint8)
    X_WC = port(f"{name}.X_WC").Eval(context).GetAsMatrix4()
    mask = np.zeros(labels.shape, np.uint16)
    names = list(station.objects)
    for label, object_name in object_labels(station).items():
        mask[labels == label] = names.index(object_name) + 1
    config = next(c.config for c in scenario.cameras if c.config.name == name)
    info = config.MakeCameras()[1].core().intrinsics()
    intrinsics = {"fx": info.focal_x(), "fy": info.focal_y(), "cx": info.center_x(), "cy": info.center_y(),
                  "width": info.width(), "height": info.height()}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = {"depth": out / "depth.png", "rgb": out / "rgb.png", "mask": out / "mask.png",
             "intrinsics": out / "intrinsics.json", "X_BC": out / "X_BC.json", "objects": out / "objects.json"}
    files["depth"].write_bytes(encode_depth_png(depth))
    files["rgb"].write_bytes(encode_png(rgb))
    files["mask"].write_bytes(encode_png(mask))
    files["intrinsics"].write_text(json.dumps(intrinsics, indent=1))
    files["X_BC"].write_text(json.dumps({"X_BC": X_WC.tolist()}, indent=1))
    files["objects"].write_text(json.dumps({str(k + 1): n for k, n in enumerate(names)}, indent=1))
    return files


def ask_service(url: str, files: dict[str, Path], out: str | Path, max_grasps: int = 20) -> dict:
    """Send the saved files to the service at ``url``; write its answer and a Meshcat page next to them."""
    from grasping.api import grasps_from_document
    from grasping.camera import decode_depth, decode_mask, decode_rgb, depth_to_cloud, read_intrinsics
    from grasping.client import GraspClient
    from grasping.draw import write_html
    from pydrake.math import RigidTransform

    K = read_intrinsics(files["intrinsics"])
    depth = decode_depth(files["depth"].read_bytes())
    mask = decode_mask(files["mask"].read_bytes(), depth.shape)
    rgb = decode_rgb(files["rgb"].read_bytes(), depth.shape)
    X_BC = json.loads(files["X_BC"].read_text())["X_BC"]
    with GraspClient(url) as client:
        doc = client.predict_document(depth, K, mask=mask, X_BC=X_BC, max_grasps=max_grasps, local_regions=True)
    out = Path(out)
    (out / "grasps.json").write_text(json.dumps(doc, indent=1))
    cloud = depth_to_cloud(depth, K, mask, rgb)
    write_html(out / "grasps.html", cloud.points_C, grasps_from_document(doc), cloud.colors, cloud.segments,
               X_VC=RigidTransform(np.asarray(X_BC)))
    return doc


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scenario", help="scenario YAML, e.g. scenarios/demo.yaml")
    parser.add_argument("--out", default="out/station_grasps", help="folder for the camera files and the answer")
    parser.add_argument("--url", default="http://127.0.0.1:8000", help="the running grasp service")
    parser.add_argument("--camera", help="camera name (default: the scenario's first)")
    args = parser.parse_args(argv)
    files = save_camera_files(args.scenario, args.out, args.camera)
    print(f"camera files -> {Path(args.out)}/ ({', '.join(p.name for p in files.values())})")
    import httpx

    try:
        doc = ask_service(args.url, files, args.out)
    except httpx.ConnectError:
        print(f"no grasp service at {args.url}: start one with `grasping serve`", file=sys.stderr)
        return 1
    objects = json.loads(files["objects"].read_text())
    for g in doc["grasps"][:5]:
        x, y, z = np.array(g["X_BG"])[:3, 3]
        print(f"  {objects.get(str(g['segment_id']), '-'):18s} score {g['score']:.3f}  width {g['width'] * 1000:4.0f} mm"
              f"  hand at ({x:+.3f}, {y:+.3f}, {z:+.3f}) m in B")
    print(f"{len(doc['grasps'])} grasps -> {Path(args.out) / 'grasps.json'}, picture -> {Path(args.out) / 'grasps.html'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``grasping``: grasps for a real camera from the command line.

    grasping predict DEPTH (--intrinsics K.json | --fx FX --fy FY --cx CX --cy CY) [--mask MASK.png]
        [--rgb RGB.png] [--depth-scale 0.001] [--generator contact_graspnet|antipodal|module:Name]
        [--checkpoint PT] [--local-regions] [--max-grasps N] [--seed S] [--camera-pose X_BC.json]
        --out grasps.json [--html grasps.html]
    grasping serve [--host 127.0.0.1] [--port 8000] [--generator ...] [--checkpoint PT]

The answer's JSON schema and the frames are described in :mod:`grasping.api`; the service in
:mod:`grasping.service`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from grasping.camera import InputError, Intrinsics, read_file, read_intrinsics
from grasping.files import write_atomically


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="grasping", description="6-DoF grasps for a Franka Panda hand from a "
                                     "depth image (Contact-GraspNet or the antipodal baseline).")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("predict", help="grasps for one depth image, written as JSON")
    p.add_argument("depth", help="depth image: 16-bit PNG (millimetres unless --depth-scale) or .npy (float metres)")
    p.add_argument("--intrinsics", help="JSON file with fx, fy, cx, cy (pixels) or K (3x3)")
    for name in ("fx", "fy", "cx", "cy"):
        p.add_argument(f"--{name}", type=float, help=f"{name} in pixels (instead of --intrinsics)")
    p.add_argument("--mask", help="label image (PNG or .npy): 0 = background, other values = object ids")
    p.add_argument("--rgb", help="colour image (PNG/JPEG) of the same size, for --html")
    p.add_argument("--depth-scale", type=float, help="metres per unit of integer depth (default 0.001)")
    p.add_argument("--depth-range", type=float, nargs=2, metavar=("MIN", "MAX"), help="keep depths in [MIN, MAX] m")
    p.add_argument("--camera-pose", help="JSON file with X_BC (4x4, the camera in the robot base frame B): "
                   "grasps then also carry X_BG, and grasps from above are preferred")
    p.add_argument("--local-regions", action="store_true", help="run the network on a cube around each masked "
                   "object (needs --mask)")
    p.add_argument("--max-grasps", type=int, default=100, help="grasps written at most, best first (default 100)")
    p.add_argument("--seed", type=int, default=0)
    _generator_arguments(p)
    p.add_argument("--out", required=True, help="where to write the grasps (JSON, schema grasping.grasps/1)")
    p.add_argument("--html", help="also write a self-contained Meshcat page of the cloud and the best grasps")

    s = sub.add_parser("serve", help="the local grasp service (HTTP, FastAPI)")
    s.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this machine "
                   "only; 0.0.0.0 exposes the service to the network)")
    s.add_argument("--port", type=int, default=8000, help="port (default 8000; 0 = any free port)")
    s.add_argument("--max-request-mb", type=float, default=64.0, help="largest request body (default 64 MB)")
    s.add_argument("--time-budget", type=float, default=60.0, help="seconds from a request's arrival to its "
                   "answer before it gets 504 (default 60)")
    s.add_argument("--max-queue", type=int, default=32, help="requests waiting at most before 503 (default 32)")
    _generator_arguments(s)

    args = parser.parse_args(argv)
    try:
        return _predict(args) if args.command == "predict" else _serve(args)
    except InputError as e:
        field = e.field.removeprefix("options.")
        flag = f"--{field.replace('_', '-')}" if field in _OPTION_FLAGS else e.field
        print(f"grasping {args.command}: {flag}: {str(e).split(': ', 1)[1]}", file=sys.stderr)
        return 2
    except (FileNotFoundError, ValueError) as e:  # checkpoint files, service limits
        print(f"grasping {args.command}: {e}", file=sys.stderr)
        return 2


_OPTION_FLAGS = ("depth_scale", "depth_range", "seed", "max_grasps", "local_regions")


def _generator_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--generator", default="contact_graspnet", help="contact_graspnet (default), antipodal, or "
                   "module:Name (a class or factory whose result has predict())")
    p.add_argument("--checkpoint", help="Contact-GraspNet checkpoint (default: the shipped network)")


def _predict(args) -> int:
    from grasping import api
    from grasping.camera import decode_depth, decode_mask, decode_rgb

    K = _intrinsics(args)
    options = {"seed": args.seed, "max_grasps": args.max_grasps, "local_regions": args.local_regions}
    if args.depth_scale is not None:
        options["depth_scale"] = args.depth_scale
    if args.depth_range is not None:
        options["depth_range"] = list(args.depth_range)
    if args.camera_pose is not None:
        options["X_BC"] = _camera_pose(args.camera_pose)
    options = api.checked_options(json.dumps(options))
    depth = decode_depth(read_file(args.depth, args.depth), options.depth_scale, field=args.depth)
    K.check_image(depth.shape, field=args.depth)
    mask = None if args.mask is None else decode_mask(read_file(args.mask, args.mask), depth.shape, args.mask)
    rgb = None if args.rgb is None else decode_rgb(read_file(args.rgb, args.rgb), depth.shape, args.rgb)
    generator, model = api.make_generator(args.generator, args.checkpoint)
    prediction = api.predict_depth(generator, depth, K, mask, rgb, options)
    doc = api.document(prediction, args.generator, model)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_atomically(out, json.dumps(doc, indent=1))
    best = f", best score {prediction.grasps.scores[0]:.3f}" if len(prediction.grasps) else ""
    print(f"{len(prediction.grasps)} grasps from {doc['n_points']} points{best} -> {out}")
    if args.html:
        from grasping.draw import write_html

        from pydrake.math import RigidTransform

        X_VC = None if options.X_BC is None else RigidTransform(np.asarray(options.X_BC))
        path = write_html(args.html, prediction.cloud.points_C, prediction.grasps, prediction.cloud.colors,
                          prediction.cloud.segments, X_VC=X_VC)
        print(f"Meshcat page -> {path}")
    return 0


def _intrinsics(args) -> Intrinsics:
    flags = {name: getattr(args, name) for name in ("fx", "fy", "cx", "cy")}
    given = [f"--{k}" for k, v in flags.items() if v is not None]
    if args.intrinsics is not None:
        if given:
            raise InputError(given[0], "give either --intrinsics or --fx --fy --cx --cy, not both")
        return read_intrinsics(args.intrinsics)
    missing = [f"--{k}" for k, v in flags.items() if v is None]
    if missing:
        raise InputError(missing[0], "missing; give --intrinsics K.json or all of --fx --fy --cx --cy (pixels)")
    try:
        return Intrinsics(**flags)
    except InputError as e:
        raise InputError("--" + e.field.split(".")[-1], str(e).split(": ", 1)[1]) from None


def _camera_pose(path: str) -> list:
    try:
        data = json.loads(Path(path).read_text())
    except OSError as e:
        raise InputError(path, f"cannot read the camera pose ({e.strerror})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise InputError(path, f"expected JSON: a 4x4 matrix or {{\"X_BC\": 4x4}} ({e})") from None
    if isinstance(data, dict):
        if set(data) != {"X_BC"}:
            raise InputError(path, f"expected a 4x4 matrix or an object with the one key X_BC, got keys {sorted(data)}")
        data = data["X_BC"]
    if not isinstance(data, list) or np.asarray(data, dtype=object).shape != (4, 4):
        raise InputError(f"{path}: X_BC", "expected a 4x4 matrix (rows)")
    return data


def _serve(args) -> int:
    from grasping import api
    from grasping.service import ServiceConfig, serve

    if not 0 <= args.port <= 65535:
        raise InputError("--port", f"expected 0-65535, got {args.port}")
    if not 0 < args.time_budget <= 3600:
        raise InputError("--time-budget", f"expected seconds in (0, 3600], got {args.time_budget}")
    if not 1 <= args.max_queue <= 10000:
        raise InputError("--max-queue", f"expected 1-10000, got {args.max_queue}")
    if not 0.001 <= args.max_request_mb <= 2048:
        raise InputError("--max-request-mb", f"expected 0.001-2048 MB, got {args.max_request_mb}")
    config = ServiceConfig(max_request_bytes=max(int(args.max_request_mb * 2**20), 1024),
                           time_budget_s=args.time_budget, max_queue=args.max_queue)
    generator, model = api.make_generator(args.generator, args.checkpoint)
    if args.host not in ("127.0.0.1", "localhost", "::1"):
        print(f"grasping serve: listening on {args.host}: reachable from other machines", file=sys.stderr)
    serve(generator, args.generator, model, host=args.host, port=args.port, config=config)
    return 0


if __name__ == "__main__":
    sys.exit(main())

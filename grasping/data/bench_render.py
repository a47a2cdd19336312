"""Which depth renderer is fastest here: the numpy z-buffer rasteriser, Drake's RenderEngineVtk, or ray
casting (grasping.data.raycast). One training scene, 640x480, the station intrinsics.

    python -m grasping.data.bench_render [--cache .cache/grasping] [--split train --objects 100]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from grasping.data import raycast, render
from grasping.data import scenes as S
from grasping.data.annotate import DEFAULT_CACHE


def _time(fn, repeat=3):
    best = np.inf
    out = None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def bench_rasterizer(scene, X_WC):
    tris = S.scene_triangles(scene)
    X_CW = np.linalg.inv(X_WC)
    return _time(lambda: render.rasterize(tris[0] @ X_CW[:3, :3].T + X_CW[:3, 3], tris[1]))


def bench_raycast(scene, X_WC, n_rays=20000):
    tris, _ = S.scene_triangles(scene)
    X_CW = np.linalg.inv(X_WC)
    tc = tris @ X_CW[:3, :3].T + X_CW[:3, 3]
    cam = render.STATION_CAMERA
    rng = np.random.default_rng(0)
    u, v = rng.integers(0, cam.width, n_rays), rng.integers(0, cam.height, n_rays)
    d = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones(n_rays)], 1)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t, _ = _time(lambda: raycast.first_hits(tc, np.zeros((n_rays, 3)), d), repeat=1)
    return t * cam.width * cam.height / n_rays, None  # extrapolated to a full image


def bench_vtk(scene, X_WC):
    from pydrake.geometry import (ClippingRange, ColorRenderCamera, DepthRange, DepthRenderCamera,  # noqa
                                  MakeRenderEngineVtk, Mesh, RenderCameraCore, RenderEngineVtkParams,
                                  SceneGraph, PerceptionProperties, RenderLabel, Box)
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.sensors import CameraInfo, RgbdSensor

    cam = render.STATION_CAMERA
    t0 = time.perf_counter()
    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlantSceneGraph(builder, 0.0)
    sg.AddRenderer("vtk", MakeRenderEngineVtk(RenderEngineVtkParams()))
    tmp = Path(tempfile.mkdtemp())
    props = PerceptionProperties()
    props.AddProperty("label", "id", RenderLabel(1))
    props.AddProperty("renderer", "accepting", {"vtk"})
    for k, (oid, X) in enumerate(zip(scene.object_ids, scene.X_WO, strict=True)):
        mesh = S._object_data(oid)[0].mesh.copy()
        mesh.apply_transform(X)
        path = tmp / f"o{k}.obj"
        _write_obj_with_normals(mesh, path)
        gid = plant.RegisterVisualGeometry(plant.world_body(), RigidTransform(), Mesh(str(path)), f"o{k}",
                                           np.array([0.5, 0.5, 0.5, 1.0]))
        del gid
    plant.RegisterVisualGeometry(plant.world_body(), RigidTransform([0, 0, -0.005]),
                                 Box(S.TABLE_SIZE, S.TABLE_SIZE, 0.01), "table", np.array([0.8, 0.8, 0.8, 1.0]))
    plant.Finalize()
    core = RenderCameraCore("vtk", CameraInfo(cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy),
                            ClippingRange(0.05, 5.0), RigidTransform())
    sensor = builder.AddSystem(RgbdSensor(sg.world_frame_id(), RigidTransform(X_WC),
                                          ColorRenderCamera(core, False),
                                          DepthRenderCamera(core, DepthRange(cam.z_near, cam.z_far))))
    builder.Connect(sg.get_query_output_port(), sensor.query_object_input_port())
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    port = sensor.depth_image_32F_output_port()
    sensor_context = sensor.GetMyContextFromRoot(context)
    port.Eval(sensor_context)
    setup = time.perf_counter() - t0
    # a later frame: a fresh context (the sensor's image cache is per context); includes context creation
    times = []
    for _ in range(3):
        t = time.perf_counter()
        ctx = diagram.CreateDefaultContext()
        port.Eval(sensor.GetMyContextFromRoot(ctx))
        times.append(time.perf_counter() - t)
    return setup, min(times)


def _write_obj_with_normals(mesh, path: Path) -> None:
    vn = mesh.vertex_normals
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in mesh.vertices]
    lines += [f"vn {x:.6f} {y:.6f} {z:.6f}" for x, y, z in vn]
    lines += [f"f {a + 1}//{a + 1} {b + 1}//{b + 1} {c + 1}//{c + 1}" for a, b, c in mesh.faces]
    path.write_text("\n".join(lines) + "\n")


def main(argv=None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--cache", default=str(DEFAULT_CACHE))
    p.add_argument("--split", default="train")
    p.add_argument("--objects", type=int, default=100)
    a = p.parse_args(argv)
    pool = S.dataset_pool(a.split, a.objects, a.cache)
    rng = np.random.default_rng(0)
    scene = S.sample_scene(pool, rng, a.cache)
    X_WC = render.sample_view(rng, np.zeros(3))
    n_faces = len(S.scene_triangles(scene)[0])
    t_rast, _ = bench_rasterizer(scene, X_WC)
    t_ray, _ = bench_raycast(scene, X_WC)
    result = {"objects": len(scene.object_ids), "triangles": n_faces, "rasterizer_s_per_view": t_rast,
              "raycast_s_per_view_extrapolated": t_ray}
    try:
        setup, frame = bench_vtk(scene, X_WC)
        result.update(vtk_setup_s_per_scene=setup, vtk_s_per_frame=frame)
    except Exception as exc:  # noqa: BLE001 (report, don't fail the benchmark)
        result["vtk_error"] = f"{type(exc).__name__}: {exc}"
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

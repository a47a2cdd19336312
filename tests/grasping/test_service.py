"""The grasp service as users run it: a real `grasping serve` process on 127.0.0.1, talked to over HTTP."""

import base64
import contextlib
import io
import json
import os
import shutil
import subprocess
import sys
import threading
import time

import httpx
import numpy as np
import pytest
import uvicorn

from grasping import synthetic as sy
from grasping.api import grasps_from_document, make_generator, predict_bytes
from grasping.camera import Intrinsics, encode_depth_png, encode_png
from grasping.cli import main as cli_main
from grasping.client import GraspClient, GraspServiceError
from grasping.service import ServiceConfig, create_app

MAX_MB = 4


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """A simulated camera's files: 16-bit depth PNG (mm), 8-bit mask PNG, intrinsics JSON, and X_BC."""
    root = tmp_path_factory.mktemp("camera")
    X_BC = sy.look_at(np.array([-0.45, 0.0, 0.5]), np.zeros(3))
    depth, labels, K = sy.depth_image(sy.table_top_primitives()[:2], X_BC, resolution=(240, 180))
    mask = np.where(labels >= 2, labels - 1, 0).astype(np.uint8)
    files = {"depth": root / "depth.png", "mask": root / "mask.png", "K": root / "K.json", "X_BC": root / "X_BC.json"}
    files["depth"].write_bytes(encode_depth_png(depth))
    files["mask"].write_bytes(encode_png(mask))
    files["K"].write_text(json.dumps(K))
    files["X_BC"].write_text(json.dumps({"X_BC": X_BC.tolist()}))
    return {"files": files, "depth": depth, "mask": mask, "K": K, "X_BC": X_BC}


@pytest.fixture(scope="module")
def server():
    """`grasping serve --port 0` in its own process; yields its base URL, port and pid."""
    from grasping.bench_service import start_server

    try:
        proc, url = start_server("--max-request-mb", str(MAX_MB))
    except RuntimeError as exc:
        pytest.fail(str(exc))
    port = int(url.rsplit(":", 1)[1])
    yield f"http://127.0.0.1:{port}", port, proc.pid
    proc.terminate()
    proc.wait(timeout=30)


def _listening(port: int) -> list[str]:
    """Local addresses listening on ``port`` (ss -ltn, else /proc/net/tcp)."""
    if shutil.which("ss"):
        out = subprocess.run(["ss", "-ltnH"], capture_output=True, text=True, check=True).stdout
        return [f[3].rsplit(":", 1)[0] for f in (line.split() for line in out.splitlines())
                if len(f) > 3 and f[3].rsplit(":", 1)[1] == str(port)]
    addresses = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if os.path.exists(table):
            with open(table) as f:
                rows = f.read().splitlines()[1:]
            for line in rows:
                local, state = line.split()[1], line.split()[3]
                host, hex_port = local.split(":")
                if state == "0A" and int(hex_port, 16) == port:
                    addresses.append("127.0.0.1" if host == "0100007F" else host)
    return addresses


def test_service_listens_on_localhost_only(server):
    _, port, _ = server
    assert _listening(port) == ["127.0.0.1"]


def test_health_model_and_openapi(server):
    url, _, _ = server
    health = httpx.get(f"{url}/v1/health").json()
    assert health["status"] == "ok" and health["generator"] == "contact_graspnet"
    model = httpx.get(f"{url}/v1/model").json()
    _, local = make_generator("contact_graspnet")
    assert model["model"]["sha256"] == local["sha256"] and model["limits"]["max_request_bytes"] == MAX_MB * 2**20
    assert model["gripper"]["approach_axis"] == "z" and model["gripper"]["closing_axis"] == "y"
    spec = httpx.get(f"{url}/openapi.json").json()
    body = spec["paths"]["/v1/grasps"]["post"]["requestBody"]["content"]
    assert set(body) == {"multipart/form-data", "application/json"}
    assert {"GraspRequest", "PredictOptions", "GraspsResponse"} <= set(spec["components"]["schemas"])


def test_same_grasps_through_service_cli_and_python(server, scene, tmp_path):
    url, _, _ = server
    files, X_BC = scene["files"], scene["X_BC"]
    # Python API, in this process
    generator, _ = make_generator("contact_graspnet")
    direct = predict_bytes(generator, files["depth"].read_bytes(), Intrinsics(**scene["K"]), files["mask"].read_bytes(),
                           options=None).grasps
    # CLI, in its own process
    out = tmp_path / "grasps.json"
    subprocess.run([sys.executable, "-m", "grasping.cli", "predict", str(files["depth"]), "--intrinsics", str(files["K"]),
                    "--mask", str(files["mask"]), "--out", str(out)], check=True, capture_output=True)
    cli = grasps_from_document(json.loads(out.read_text()))
    # Service, through the Python client (arrays in, files encoded by the client) and raw multipart (curl's way)
    with GraspClient(url) as client:
        served = client.predict(scene["depth"], scene["K"], mask=scene["mask"])
        in_B = client.predict_document(scene["depth"], scene["K"], mask=scene["mask"], X_BC=X_BC, max_grasps=5)
    raw = httpx.post(f"{url}/v1/grasps", files={"depth": files["depth"].read_bytes(), "mask": files["mask"].read_bytes()},
                     data={"intrinsics": files["K"].read_text()}).json()
    assert len(direct) > 10
    # the same grasps to float32 noise: batch norm's per-view statistics sum in an order that depends on the
    # process's thread count (the tests run torch on one thread, the CLI and the service on the machine's)
    for other in (cli, served, grasps_from_document(raw)):
        assert len(other) == len(direct)
        np.testing.assert_allclose(other.X, direct.X, atol=2e-5)
        np.testing.assert_allclose(other.scores, direct.scores, atol=2e-5)
        np.testing.assert_array_equal(other.segment_ids, direct.segment_ids)
    assert len(in_B["grasps"]) == 5
    np.testing.assert_allclose(in_B["grasps"][0]["X_BG"], X_BC @ np.array(in_B["grasps"][0]["X_CG"]), atol=1e-12)
    # the JSON form gives the same answer as multipart
    body = {"depth": base64.b64encode(files["depth"].read_bytes()).decode(), "intrinsics": scene["K"],
            "mask": base64.b64encode(files["mask"].read_bytes()).decode(), "options": {"max_grasps": 3}}
    as_json = grasps_from_document(httpx.post(f"{url}/v1/grasps", json=body, timeout=60).json())
    np.testing.assert_allclose(as_json.X, direct.X[:3], atol=2e-5)


def _npy(array) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array)
    return buffer.getvalue()


def _malformed(scene) -> list[tuple[str, dict, str]]:
    """200 malformed requests: (name, httpx request arguments, the field the answer must name)."""
    depth_png = scene["files"]["depth"].read_bytes()
    mask_png = scene["files"]["mask"].read_bytes()
    K = scene["K"]
    h, w = scene["depth"].shape
    good_k = json.dumps(K)

    def form(depth=depth_png, intrinsics=good_k, options=None, **extra):
        files = {"depth": ("d.png", depth)} if depth is not None else {}
        files.update({k: (f"{k}.png", v) for k, v in extra.items() if isinstance(v, bytes)})
        data = {"intrinsics": intrinsics} if intrinsics is not None else {}
        if options is not None:
            data["options"] = options if isinstance(options, str) else json.dumps(options)
        data.update({k: v for k, v in extra.items() if isinstance(v, str)})
        return {"files": files, "data": data} if files else {"data": data, "files": {"x": ("x", b"")}}

    cases = [
        ("no depth", {"files": {"mask": ("m.png", mask_png)}, "data": {"intrinsics": good_k}}, "depth"),
        ("no intrinsics", form(intrinsics=None), "intrinsics"),
        ("depth as text", {"data": {"depth": "123", "intrinsics": good_k}, "files": {"mask": ("m", mask_png)}}, "depth"),
        ("unknown part", form(colour=b"abc"), "colour"),
        ("plain text body", {"content": b"hello", "headers": {"content-type": "text/plain"}}, "content-type"),
        ("no content type", {"content": b"hello"}, "content-type"),
        ("json not json", {"content": b"{nope", "headers": {"content-type": "application/json"}}, "body"),
        ("json array", {"json": [1, 2]}, "body"),
        ("json no depth", {"json": {"intrinsics": K}}, "depth"),
        ("json depth number", {"json": {"depth": 5, "intrinsics": K}}, "depth"),
        ("json bad base64", {"json": {"depth": "%%%", "intrinsics": K}}, "depth"),
        ("json unknown key", {"json": {"depth": "", "intrinsics": K, "extra": 1}}, "extra"),
        ("json intrinsics list", {"json": {"depth": base64.b64encode(depth_png).decode(), "intrinsics": [1, 2]}},
         "intrinsics"),
        ("broken multipart", {"content": b"--xx\r\nContent-Disposition: form-data; name=\"depth\"\r\n\r\nabc",
                              "headers": {"content-type": "multipart/form-data; boundary=xx"}}, None),
        ("intrinsics not json", form(intrinsics="{fx: 1"), "intrinsics"),
        ("intrinsics array", form(intrinsics="[600, 600, 120, 90]"), "intrinsics"),
        ("K and fx", form(intrinsics=json.dumps({**K, "K": [[1, 0, 1], [0, 1, 1], [0, 0, 1]]})), "intrinsics.K"),
        ("K skewed", form(intrinsics=json.dumps({"K": [[600, 3, 120], [0, 600, 90], [0, 0, 1]]})), "intrinsics.K"),
        ("K short", form(intrinsics=json.dumps({"K": [600, 0, 120]})), "intrinsics.K"),
        ("wrong size", form(intrinsics=json.dumps({**K, "width": w + 1})), "depth"),
        ("principal point far away", form(intrinsics=json.dumps({**K, "cx": 10 * w})), "intrinsics.cx"),
        ("options not json", form(options="{seed"), "options"),
        ("options array", form(options="[1]"), "options"),
        ("local regions without mask", form(options={"local_regions": True}), "options.local_regions"),
        ("mask wrong size", form(mask=encode_png(np.zeros((h, w + 3), np.uint8))), "mask"),
        ("mask float", form(mask=_npy(np.zeros((h, w), np.float32))), "mask"),
        ("mask negative", form(mask=_npy(-np.ones((h, w), np.int32))), "mask"),
        ("mask truncated", form(mask=mask_png[: len(mask_png) // 2]), "mask"),
        ("mask rgb", form(mask=encode_png(np.zeros((h, w, 3), np.uint8))), "mask"),
        ("rgb wrong size", form(rgb=encode_png(np.zeros((4, 4, 3), np.uint8))), "rgb"),
        ("rgb garbage", form(rgb=b"\x00" * 100), "rgb"),
        ("depth 8-bit rgb", form(depth=encode_png(np.zeros((h, w, 3), np.uint8))), "depth"),
        ("depth all zero", form(depth=encode_depth_png(np.zeros((h, w)))), "depth"),
        ("depth float mm", form(depth=_npy(scene["depth"] * 1000)), "depth"),
        ("depth 3d npy", form(depth=_npy(np.ones((h, w, 2)))), "depth"),
        ("depth int8 npy", form(depth=_npy(np.ones((h, w), np.int8))), "depth"),
        ("depth object npy", form(depth=b"\x93NUMPY\x01\x00v\x00{'descr': '|O', 'fortran_order': False, 'shape': (1,), }"
                                  + b" " * 50 + b"\n" + b"\x80\x04N."), "depth"),
        ("depth huge npy", form(depth=_npy(np.ones((1, 5000), np.float32))), "depth"),
        ("depth huge png", form(depth=encode_png(np.zeros((1, 6000), np.uint16))), "depth"),
        ("depth empty", form(depth=b""), "depth"),
        ("body too large", form(depth=b"\x00" * (MAX_MB * 2**20 + 10)), "body"),
    ]
    for key, values in {"fx": [-600, 0, "600", None, True, 1e400, [600]], "fy": [-1, "x"], "cx": [None, "1", float("inf")],
                        "cy": [[], {}], "width": [0, 1.5, -3, 10**9], "height": ["180"]}.items():
        for v in values:
            k = {**K, key: v} if v is not None else {x: y for x, y in K.items() if x != key}
            text = json.dumps(k).replace("Infinity", "1e400")
            cases.append((f"intrinsics {key}={v!r}", form(intrinsics=text), f"intrinsics.{key}"))
    for key, values in {"seed": [-1, "3", 1.5, 2**40, True], "max_grasps": [0, -5, 10**6, "10"],
                        "local_regions": ["yes", 1], "depth_scale": [0, -0.001, "0.001", 2.0],
                        "depth_range": [[1.0], [2.0, 1.0], [-1, 2], "0-2"], "up_C": [[0, 0, 0], [1, 2], ["a", 1, 1]],
                        "X_BC": [[[1, 0], [0, 1]], (2 * np.eye(4)).tolist(), "eye"], "colour": [1]}.items():
        for v in values:
            cases.append((f"option {key}={v!r}", form(options={key: v}), f"options.{key}"))
    for text in ('{"seed": NaN}', '{"depth_scale": Infinity}', '{"max_grasps": 1e400}'):
        cases.append((f"option {text}", form(options=text), "options." + text.split('"')[1]))
    rng = np.random.default_rng(0)
    # truncated depth PNGs and flipped bytes in them
    for cut in np.linspace(1, len(depth_png) - 1, 40).astype(int):
        cases.append((f"depth cut at {cut}", form(depth=depth_png[:cut]), "depth"))
    while len(cases) < 185:
        garbage = rng.integers(0, 256, int(rng.integers(1, 2000)), dtype=np.uint8).tobytes()
        cases.append((f"depth garbage {len(cases)}", form(depth=garbage), "depth"))
    # NaN or inf depths at random pixels of a float image
    while len(cases) < 200:
        d = scene["depth"].astype(np.float32)
        d[rng.integers(0, h), rng.integers(0, w)] = [np.nan, np.inf, -np.inf][len(cases) % 3]
        cases.append((f"non-finite depth {len(cases)}", form(depth=_npy(d)), "depth"))
    return cases


def test_200_malformed_requests_get_4xx_naming_the_field(server, scene):
    url, _, _ = server
    cases = _malformed(scene)
    assert len(cases) == 200
    with httpx.Client(base_url=url, timeout=60) as http:
        for name, request, field in cases:
            response = http.post("/v1/grasps", **request)
            assert 400 <= response.status_code < 500, (name, response.status_code, response.text[:300])
            body = response.json()
            assert "\n" not in body["detail"], name
            if field is not None:
                assert body["field"] == field or body["field"].startswith(field + "."), (name, body)
                assert body["detail"].startswith(body["field"] + ": "), (name, body)
        assert http.get("/v1/health").json()["status"] == "ok"
        # and it still answers a good request
        ok = http.post("/v1/grasps", files={"depth": scene["files"]["depth"].read_bytes()},
                       data={"intrinsics": json.dumps(scene["K"]), "options": '{"max_grasps": 2}'})
        assert ok.status_code == 200 and len(ok.json()["grasps"]) == 2


def test_client_raises_the_services_message(server, scene):
    url, _, _ = server
    with GraspClient(url) as client, pytest.raises(GraspServiceError) as info:
        client.predict(scene["depth"], {**scene["K"], "fx": -1})
    assert info.value.status == 422 and info.value.field == "intrinsics.fx"


@contextlib.contextmanager
def _serving(app):
    """``app`` served by uvicorn on 127.0.0.1 (any free port) in a thread of this process; yields an httpx client."""
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=0, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    while not server.started:
        time.sleep(0.02)
    port = server.servers[0].sockets[0].getsockname()[1]
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=60) as http:
            yield http
    finally:
        server.should_exit = True
        thread.join(timeout=30)


class _SlowGenerator:
    """A real generator (the antipodal baseline) that takes ``delay`` seconds longer."""

    def __init__(self, delay: float):
        from grasping.antipodal import AntipodalGenerator

        self.delay, self.inner, self.calls = delay, AntipodalGenerator(), 0

    def predict(self, points_C, segments=None, **kwargs):
        self.calls += 1
        time.sleep(self.delay)
        return self.inner.predict(points_C, segments, **kwargs)


def test_time_budget_and_queue_limit(scene):
    depth = scene["files"]["depth"].read_bytes()
    request = {"files": {"depth": depth}, "data": {"intrinsics": json.dumps(scene["K"])}}
    slow = _SlowGenerator(1.0)
    app = create_app(slow, "slow", config=ServiceConfig(time_budget_s=0.3, max_queue=1))
    with _serving(app) as http:
        late = http.post("/v1/grasps", **request)
        assert late.status_code == 504 and "time budget of 0.3 s" in late.json()["detail"]
        results = []
        threads = [threading.Thread(target=lambda: results.append(http.post("/v1/grasps", **request).status_code))
                   for _ in range(3)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert 503 in results  # one waits at most; the others are turned away or time out
        assert http.get("/v1/health").json()["status"] == "ok"
    fast = create_app(_SlowGenerator(0.0), "fast", config=ServiceConfig(time_budget_s=30))
    with _serving(fast) as http:
        assert http.post("/v1/grasps", **request).status_code == 200


def test_cli_errors_are_one_line_naming_the_flag(scene, tmp_path, capsys):
    files = scene["files"]
    out = str(tmp_path / "g.json")
    cases = [([str(files["depth"]), "--fx", "-3", "--fy", "1", "--cx", "1", "--cy", "1"], "--fx"),
             ([str(files["depth"]), "--fx", "3"], "--fy"),
             ([str(files["depth"]), "--intrinsics", str(files["K"]), "--fx", "3"], "--fx"),
             ([str(files["depth"]), "--intrinsics", str(files["K"]), "--seed", "-1"], "--seed"),
             ([str(files["depth"]), "--intrinsics", str(files["K"]), "--local-regions"], "--local-regions"),
             ([str(files["depth"]), "--intrinsics", str(files["K"]), "--depth-scale", "nan"], "--depth-scale"),
             ([str(files["K"]), "--intrinsics", str(files["K"])], str(files["K"])),
             ([str(tmp_path / "missing.png"), "--intrinsics", str(files["K"])], str(tmp_path / "missing.png")),
             ([str(files["depth"]), "--intrinsics", str(files["K"]), "--mask", str(files["K"])], str(files["K"])),
             ([str(files["depth"]), "--intrinsics", str(files["K"]), "--camera-pose", str(files["K"])], str(files["K"])),
             ([str(files["depth"]), "--intrinsics", str(files["K"]), "--generator", "nope"], "generator")]
    for args, flag in cases:
        assert cli_main(["predict", *args, "--out", out]) == 2, args
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"grasping predict: {flag}"), (args, err)
    assert not os.path.exists(out)
    assert cli_main(["serve", "--port", "70000"]) == 2
    assert "--port" in capsys.readouterr().err


def test_cli_writes_grasps_in_the_base_frame_and_a_page(scene, tmp_path):
    files = scene["files"]
    out, page = tmp_path / "g.json", tmp_path / "g.html"
    assert cli_main(["predict", str(files["depth"]), "--intrinsics", str(files["K"]), "--mask", str(files["mask"]),
                     "--camera-pose", str(files["X_BC"]), "--generator", "antipodal", "--max-grasps", "4",
                     "--out", str(out), "--html", str(page)]) == 0
    doc = json.loads(out.read_text())
    assert len(doc["grasps"]) == 4 and doc["generator"] == "antipodal"
    X_BG = np.array(doc["grasps"][0]["X_BG"])
    np.testing.assert_allclose(X_BG, scene["X_BC"] @ np.array(doc["grasps"][0]["X_CG"]), atol=1e-12)
    assert page.stat().st_size > 10_000


def test_station_example_asks_the_service(server, tmp_path):
    """examples/grasps_from_station.py: the simulated station's camera files -> the service -> grasps + page."""
    import importlib.util

    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    spec = importlib.util.spec_from_file_location("grasps_from_station",
                                                  os.path.join(root, "examples", "grasps_from_station.py"))
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    url, _, _ = server
    files = example.save_camera_files(os.path.join(root, "scenarios", "demo.yaml"), tmp_path)
    K = json.loads(files["intrinsics"].read_text())
    assert (K["width"], K["height"], K["fx"]) == (640, 480, 615.0)
    objects = json.loads(files["objects"].read_text())
    assert len(objects) == 8
    doc = example.ask_service(url, files, tmp_path, max_grasps=5)
    assert len(doc["grasps"]) == 5 and doc["n_segments"] >= 6
    assert all(str(g["segment_id"]) in objects for g in doc["grasps"])
    # grasps land on the table's objects: their contacts in B lie above the table top (z = 0), within the table
    X_BC = np.array(json.loads(files["X_BC"].read_text())["X_BC"])
    for g in doc["grasps"]:
        p_B = X_BC[:3, :3] @ np.array(g["contact_C"]) + X_BC[:3, 3]
        assert 0.0 < p_B[2] < 0.35 and 0.2 < p_B[0] < 1.0, p_B
    assert (tmp_path / "grasps.html").stat().st_size > 100_000

"""Latency and throughput of the grasp service against calling the generator directly.

    python -m grasping.bench_service [--requests 100] [--clients 8] [--direct 20] [--no-write]

One request: a simulated 320x240 depth camera (16-bit PNG, millimetres) of five objects on a table with
their mask, the shipped Contact-GraspNet at its default settings, 100 grasps back. Measured in one run on
this machine: ``predict_bytes`` called in this process (``--direct`` times), then a real ``grasping serve``
process on 127.0.0.1: ``--direct`` requests from one client one after another, then ``--requests``
requests from ``--clients`` concurrent clients (each its own connection). Requests run one at a time in
the service, so with 8 clients a request's latency is mostly its wait in the queue; the server's own time
per request (decode + predict, from the answer's ``timing_s``) is reported beside it. Writes the
``## Grasp service`` section of BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import datetime
import json
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from grasping import synthetic as sy
from grasping.benchmarks import machine, write_section

BENCHMARKS = Path(__file__).resolve().parents[1] / "BENCHMARKS.md"
SECTION = "## Grasp service"


def request_files() -> tuple[bytes, bytes, dict]:
    """(depth PNG, mask PNG, intrinsics) of the benchmark's camera view."""
    from grasping.camera import encode_depth_png, encode_png

    X_WC = sy.look_at(np.array([-0.55, 0.0, 0.65]), np.zeros(3))
    depth, labels, K = sy.depth_image(sy.table_top_primitives(), X_WC, resolution=(320, 240))
    mask = np.where(labels >= 2, labels - 1, 0).astype(np.uint8)
    return encode_depth_png(depth), encode_png(mask), K


def start_server(*args: str, timeout: float = 120.0) -> tuple[subprocess.Popen, str]:
    """``grasping serve --port 0 ARGS`` in its own process; returns it and its base URL once uvicorn listens
    (RuntimeError with its output if it exits or stays silent for ``timeout`` s)."""
    proc = subprocess.Popen([sys.executable, "-m", "grasping.cli", "serve", "--port", "0", *args],
                            stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if not line and proc.poll() is not None:
            break
        lines.append(line)
        found = re.search(r"Uvicorn running on (http://127\.0\.0\.1:\d+)", line)
        if found:
            threading.Thread(target=proc.stderr.read, daemon=True).start()  # keep its log pipe drained
            return proc, found.group(1)
    proc.kill()
    raise RuntimeError("grasping serve did not start:\n" + "".join(lines))


def percentile(values, q) -> float:
    return float(np.percentile(np.asarray(values), q))


def main(argv: list[str] | None = None) -> int:
    import httpx
    from tqdm import tqdm

    from grasping.api import make_generator, predict_bytes
    from grasping.camera import Intrinsics

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--requests", type=int, default=100)
    parser.add_argument("--clients", type=int, default=8)
    parser.add_argument("--direct", type=int, default=20)
    parser.add_argument("--no-write", action="store_true", help="print only; leave BENCHMARKS.md alone")
    args = parser.parse_args(argv)
    started = datetime.date.today().isoformat()
    host = machine()
    depth, mask, K = request_files()

    generator, _ = make_generator("contact_graspnet")
    predict_bytes(generator, depth, Intrinsics(**K), mask)  # warm-up
    direct = []
    for _ in tqdm(range(args.direct), desc="direct predict"):
        t = time.perf_counter()
        predict_bytes(generator, depth, Intrinsics(**K), mask)
        direct.append(time.perf_counter() - t)
    del generator

    proc, url = start_server()
    files = {"depth": ("depth.png", depth), "mask": ("mask.png", mask)}
    data = {"intrinsics": json.dumps(K)}
    try:
        with httpx.Client(base_url=url, timeout=600) as http:
            for _ in range(2):
                http.post("/v1/grasps", files=files, data=data).raise_for_status()
            single, single_server = [], []
            for _ in tqdm(range(args.direct), desc="1 client"):
                t = time.perf_counter()
                answer = http.post("/v1/grasps", files=files, data=data)
                single.append(time.perf_counter() - t)
                single_server.append(sum(answer.json()["timing_s"].values()))
        latencies, server_times, errors = [], [], []
        todo = iter(range(args.requests))
        lock = threading.Lock()
        bar = tqdm(total=args.requests, desc=f"{args.clients} clients")

        def client():
            with httpx.Client(base_url=url, timeout=600) as http:
                while True:
                    with lock:
                        if next(todo, None) is None:
                            return
                    t = time.perf_counter()
                    try:
                        answer = http.post("/v1/grasps", files=files, data=data)
                        ok = answer.status_code == 200
                    except httpx.HTTPError as e:
                        ok, answer = False, e
                    with lock:
                        if ok:
                            latencies.append(time.perf_counter() - t)
                            server_times.append(sum(answer.json()["timing_s"].values()))
                        else:
                            errors.append(str(getattr(answer, "status_code", answer)))
                        bar.update()

        t0 = time.perf_counter()
        threads = [threading.Thread(target=client) for _ in range(args.clients)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        wall = time.perf_counter() - t0
        bar.close()
    finally:
        proc.terminate()
        proc.wait(timeout=30)

    d50 = percentile(direct, 50)
    rows = [
        ("`predict_bytes` in this process", len(direct), d50, percentile(direct, 99), "", ""),
        ("service, 1 client, one request at a time", len(single), percentile(single, 50), percentile(single, 99),
         f"{percentile(single, 50) / d50:.2f}", f"{len(single) / sum(single):.2f}"),
        (f"service, {args.clients} concurrent clients", len(latencies), percentile(latencies, 50),
         percentile(latencies, 99), f"{percentile(latencies, 50) / d50:.2f}", f"{len(latencies) / wall:.2f}"),
        (f"  server time per request ({args.clients} clients)", len(server_times), percentile(server_times, 50),
         percentile(server_times, 99), f"{percentile(server_times, 50) / d50:.2f}", ""),
    ]
    table = ["| path | requests | p50 (s) | p99 (s) | p50 / direct p50 | throughput (1/s) |", "|---|---|---|---|---|---|"]
    table += [f"| {name} | {n} | {p50:.3f} | {p99:.3f} | {ratio} | {tput} |" for name, n, p50, p99, ratio, tput in rows]
    section = "\n".join([
        SECTION, "",
        (f"`python -m grasping.bench_service --requests {args.requests} --clients {args.clients} "
         f"--direct {args.direct}` (`make bench`), {started}, {host}."), "",
        ("One request: a simulated 320x240 depth PNG (mm) of five objects on a table with its mask, the shipped "
         "Contact-GraspNet at its default settings, up to 100 grasps back. The service runs requests one at a time "
         "(queued), so with several clients the latency is mostly waiting; the server's own time (decode + "
         "predict) is the last row."), "",
        *table, "",
        f"Errors: {len(errors)} of {args.requests}" + (f" ({', '.join(sorted(set(errors)))})" if errors else "") + ".",
        "",
        (f"Reading: on its own the service adds {100 * (percentile(single, 50) / d50 - 1):+.0f} % to a request "
         f"(1 client: p50 {percentile(single, 50):.3f} s against {d50:.3f} s in process); under load the work per "
         f"request stays {percentile(server_times, 50) / d50:.2f}x the direct call, while with {args.clients} "
         f"clients each request also waits for those ahead of it (latency p50 {percentile(latencies, 50):.1f} s) "
         f"and the throughput ({len(latencies) / wall:.2f} requests/s) is that of one request after another. "
         "The 1-minute load at start is in the first line: other jobs on the machine slow every row alike."),
    ])
    print(section)
    if not args.no_write:
        write_section(BENCHMARKS, section)
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())

"""A killed run leaves no worker behind: the local pool's workers die with the process that started them."""

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


def test_workers_die_when_the_run_is_killed(tmp_path):
    script = textwrap.dedent(f"""
        import os, time
        from grasping.parallel import map_tasks

        def task(i):
            open(os.path.join({str(tmp_path)!r}, f"worker_{{os.getpid()}}"), "w").close()
            time.sleep(120)
            return i

        if __name__ == "__main__":
            for _ in map_tasks(task, range(2), executor="local", workers=2):
                pass
    """)
    path = tmp_path / "run.py"
    path.write_text(script)
    run = subprocess.Popen([sys.executable, str(path)], cwd=tmp_path,
                           env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    deadline = time.monotonic() + 120
    while len(list(tmp_path.glob("worker_*"))) < 2 and time.monotonic() < deadline:
        time.sleep(0.2)
    workers = [int(p.name.split("_")[1]) for p in tmp_path.glob("worker_*")]
    assert len(workers) == 2 and all(_alive(w) for w in workers)
    os.kill(run.pid, signal.SIGKILL)
    run.wait()
    deadline = time.monotonic() + 10
    while any(_alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(w) for w in workers), "a worker outlived the killed run"


def _sleep_task(args):
    directory, i = args
    open(os.path.join(directory, f"worker_{os.getpid()}"), "w").close()
    time.sleep(60)
    return i


def test_a_killed_worker_is_one_clear_error_and_stops_the_others(tmp_path):
    from grasping.parallel import WorkerDied, map_tasks

    def kill_one():
        deadline = time.monotonic() + 120
        while len(list(tmp_path.glob("worker_*"))) < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
        os.kill(int(sorted(tmp_path.glob("worker_*"))[0].name.split("_")[1]), signal.SIGKILL)

    import threading

    killer = threading.Thread(target=kill_one)
    killer.start()
    t0 = time.monotonic()
    with pytest.raises(WorkerDied, match=r"ended abruptly .* 2 of 2 tasks unfinished; rerun to resume"):
        list(map_tasks(_sleep_task, [(str(tmp_path), 0), (str(tmp_path), 1)], executor="local", workers=2))
    killer.join()
    assert time.monotonic() - t0 < 50  # it did not wait for the other worker's task to end
    workers = [int(p.name.split("_")[1]) for p in tmp_path.glob("worker_*")]
    deadline = time.monotonic() + 10
    while any(_alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(w) for w in workers)

"""The executor gives the same results serially and with 1 or 2 local worker processes."""

import functools

import numpy as np
import pytest

from grasping.data.annotate import Annotation, annotate_cached
from grasping.data.objects import object_id
from grasping.parallel import map_tasks, ray_available


def _square(x):
    return x * x


def _annotate(args):
    oid, cache = args
    return str(annotate_cached(oid, cache, n_samples=150, n_approach=4))


def test_map_tasks_serial_and_local_agree():
    items = list(range(7))
    serial = dict(map_tasks(_square, items, "serial"))
    assert serial == {i: i * i for i in items}
    assert dict(map_tasks(_square, items, "local", workers=2)) == serial
    assert [i for i, _ in map_tasks(_square, items, "local", workers=2, ordered=True)] == items
    with pytest.raises(ValueError):
        list(map_tasks(_square, items, "nope"))


def test_annotation_identical_with_one_and_two_workers(tmp_path):
    ids = [object_id("train", i) for i in (0, 4, 10)]
    out = {}
    for workers in (1, 2):
        cache = tmp_path / f"w{workers}"
        paths = dict(map_tasks(_annotate, [(o, cache) for o in ids], "local", workers=workers))
        out[workers] = [Annotation.load(paths[i]) for i in range(len(ids))]
    for a, b in zip(out[1], out[2]):
        assert a.object_id == b.object_id
        assert np.array_equal(a.X, b.X) and np.array_equal(a.positive, b.positive)


@pytest.mark.skipif(not ray_available(), reason="ray is not installed")
def test_ray_executor_agrees(tmp_path):
    # ray workers import the task function: use functions of installed packages
    items = list(range(-3, 3))
    assert dict(map_tasks(abs, items, "ray", workers=2)) == dict(map_tasks(abs, items, "serial"))
    ids = [object_id("train", i) for i in (0, 4)]
    out = {}
    for executor in ("serial", "ray"):
        task = functools.partial(annotate_cached, cache=tmp_path / executor, n_samples=150, n_approach=4)
        paths = dict(map_tasks(task, ids, executor, workers=2))
        out[executor] = [Annotation.load(paths[i]) for i in range(len(ids))]
    for a, b in zip(out["serial"], out["ray"]):
        assert np.array_equal(a.X, b.X) and np.array_equal(a.positive, b.positive)

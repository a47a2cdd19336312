import numpy as np
import pytest

from grasping.types import GraspSet


def _set(n=3, frame="C"):
    X = np.tile(np.eye(4), (n, 1, 1))
    X[:, :3, 3] = np.arange(3 * n).reshape(n, 3)
    return GraspSet(X, np.linspace(0.01, 0.03, n), np.array([0.2, 0.9, 0.5])[:n], np.ones((n, 3)) * 0.1,
                    np.arange(n), frame)


def test_len_empty_and_dtypes():
    g = _set()
    assert len(g) == 3 and g.X.dtype == np.float64 and g.segment_ids.dtype == np.int64
    e = GraspSet.empty("W")
    assert len(e) == 0 and e.frame == "W" and e.contacts.shape == (0, 3) and e.X.shape == (0, 4, 4)


@pytest.mark.parametrize("field, value, message", [
    ("X", np.zeros((3, 3, 3)), "X must have shape"),
    ("widths", np.zeros(2), "widths must have shape"),
    ("scores", np.zeros((3, 1)), "scores must have shape"),
    ("contacts", np.zeros((3, 2)), "contacts must have shape"),
    ("segment_ids", np.zeros(4, int), "segment_ids must have shape"),
    ("segment_ids", np.zeros(3), "must be integers"),
    ("frame", "", "frame"),
])
def test_shape_validation(field, value, message):
    g = _set()
    kwargs = dict(X=g.X, widths=g.widths, scores=g.scores, contacts=g.contacts, segment_ids=g.segment_ids,
                  frame=g.frame)
    kwargs[field] = value
    with pytest.raises(ValueError, match=message):
        GraspSet(**kwargs)


def test_transformed_re_expresses_poses_and_contacts():
    g = _set()
    X_WC = np.eye(4)
    X_WC[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    X_WC[:3, 3] = [1.0, 2.0, 3.0]
    w = g.transformed(X_WC, "W")
    assert w.frame == "W"
    np.testing.assert_allclose(w.X[1, :3, 3], X_WC[:3, :3] @ g.X[1, :3, 3] + X_WC[:3, 3])
    np.testing.assert_allclose(w.X[:, :3, :3], np.einsum("ij,njk->nik", X_WC[:3, :3], g.X[:, :3, :3]))
    np.testing.assert_allclose(w.contacts[0], X_WC[:3, :3] @ [0.1, 0.1, 0.1] + [1, 2, 3])
    np.testing.assert_array_equal(w.widths, g.widths)
    back = w.transformed(np.linalg.inv(X_WC), "C")
    np.testing.assert_allclose(back.X, g.X, atol=1e-12)
    with pytest.raises(ValueError, match="4x4"):
        g.transformed(np.eye(3), "W")


def test_select_and_sort():
    g = _set()
    s = g.sorted_by_score()
    np.testing.assert_array_equal(s.scores, [0.9, 0.5, 0.2])
    np.testing.assert_array_equal(s.segment_ids, [1, 2, 0])
    m = g.select(np.array([True, False, True]))
    np.testing.assert_array_equal(m.segment_ids, [0, 2])
    i = g.select(np.array([2, 0]))
    np.testing.assert_array_equal(i.widths, g.widths[[2, 0]])
    assert len(g.select(np.array([], dtype=int))) == 0
    with pytest.raises(ValueError, match="mask"):
        g.select(np.array([True, False]))


def test_concatenate_keeps_order_and_needs_one_frame():
    a, b = _set(3), _set(2)
    c = GraspSet.concatenate([a, b])
    assert len(c) == 5 and c.frame == a.frame
    np.testing.assert_array_equal(c.scores, np.concatenate([a.scores, b.scores]))
    np.testing.assert_array_equal(c.X[3:], b.X)
    with pytest.raises(ValueError, match="different frames"):
        GraspSet.concatenate([a, b.transformed(np.eye(4), "W")])
    with pytest.raises(ValueError, match="at least one"):
        GraspSet.concatenate([])

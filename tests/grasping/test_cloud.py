import numpy as np
import pytest

from grasping.cloud import fit_plane, voxel_downsample


def test_voxel_downsample_centroids_labels_counts():
    pts = np.array([[0.001, 0.001, 0.001], [0.003, 0.003, 0.003], [0.001, 0.001, 0.002], [0.011, 0.0, 0.0]])
    c, lab, n = voxel_downsample(pts, 0.005, np.array([1, 1, 2, 1]))
    assert n.tolist() == [2, 1, 1] and lab.tolist() == [1, 2, 1]
    np.testing.assert_allclose(c, [[0.002, 0.002, 0.002], [0.001, 0.001, 0.002], [0.011, 0.0, 0.0]])
    c, lab, n = voxel_downsample(pts, 0.005)
    assert lab is None and n.tolist() == [3, 1] and np.isclose(c[0, 2], 0.002)
    empty = voxel_downsample(np.zeros((0, 3)), 0.01, np.zeros(0, int))
    assert empty[0].shape == (0, 3) and len(empty[1]) == 0 and len(empty[2]) == 0
    with pytest.raises(ValueError, match="voxel"):
        voxel_downsample(pts, 0.0)


def test_fit_plane_finds_the_table_among_outliers():
    rng = np.random.default_rng(0)
    n_true = np.array([0.0, 0.6, 0.8])
    e1, e2 = np.array([1.0, 0, 0]), np.cross(n_true, [1.0, 0, 0])
    table = (rng.random((400, 1)) - 0.5) * e1 + (rng.random((400, 1)) - 0.5) * e2 + 0.3 * n_true
    table += rng.normal(0, 0.001, (400, 1)) * n_true
    clutter = rng.random((100, 3)) * 0.2 + [0, 0, 0.5]
    n, c, inliers = fit_plane(np.concatenate([table, clutter]), threshold=0.004, seed=1)
    assert abs(abs(n @ n_true) - 1) < 1e-3 and np.isclose(abs(c), 0.3, atol=1e-3)
    assert inliers[:400].mean() > 0.99 and inliers[400:].mean() < 0.1
    # the vetoed hypotheses are never the answer; fewer than 3 points: no plane
    assert fit_plane(table, accept=lambda normals, offsets: np.zeros(len(normals), bool)) is None
    assert fit_plane(table[:2]) is None

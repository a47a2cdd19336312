"""Both generators refuse garbage clouds and arguments by name, and never answer degenerate input."""

import numpy as np
import pytest

from grasping.antipodal import AntipodalGenerator
from grasping.cloud import has_distinct, unit_vector
from grasping.contact_graspnet.inference import ContactGraspNetGenerator
from grasping.synthetic import table_top_cloud


@pytest.fixture(scope="module", params=["antipodal", "contact_graspnet"])
def generator(request):
    return AntipodalGenerator() if request.param == "antipodal" else ContactGraspNetGenerator.from_checkpoint()


@pytest.fixture(scope="module")
def cloud():
    return table_top_cloud(4000).points_C


def test_identical_points_are_one_point(generator, cloud):
    assert len(generator.predict(np.ones((500, 3)))) == 0
    assert len(generator.predict(np.r_[np.ones((500, 3)), cloud[:10]])) == 0  # 11 distinct points
    assert len(generator.predict(cloud)) > 0


@pytest.mark.parametrize("kwargs, message", [
    ({"scale": 1e20}, "coordinates up to 1.*e\\+20; expected metres"),
    ({"scale": -5e3}, "expected metres within 1000 m"),
    ({"up_C": "up"}, "up_C must be a finite non-zero 3-vector"),
    ({"up_C": [0, 0, 0]}, "up_C must be"),
    ({"up_C": [np.nan, 0, 1]}, "up_C must be"),
    ({"seed": -1}, "seed must be an integer >= 0, got -1"),
    ({"seed": 1.5}, "seed must be an integer"),
    ({"seed": True}, "seed must be an integer"),
])
def test_bad_arguments_are_named(generator, cloud, kwargs, message):
    kwargs = dict(kwargs)
    points = cloud * kwargs.pop("scale", 1.0)
    with pytest.raises(ValueError, match=message):
        generator.predict(points, **kwargs)


def test_huge_up_vectors_keep_their_direction():
    np.testing.assert_allclose(unit_vector([1e308, 1e308, 1e308], "up_C"), np.full(3, 3 ** -0.5))
    np.testing.assert_allclose(unit_vector([0, 0, 1e-300 * 1e292], "up_C"), [0, 0, 1])


def test_distinct_points_are_counted_at_a_tenth_of_a_millimetre():
    rng = np.random.default_rng(0)
    assert not has_distinct(np.ones((100, 3)) + rng.uniform(0, 5e-5, (100, 3)), 2)
    assert has_distinct(np.ones((100, 3)) + np.arange(100)[:, None] * 1e-3, 100)
    big = np.r_[np.zeros((50000, 3)), rng.uniform(0, 1, (40, 3))]  # the sample may miss the few distinct ones
    assert has_distinct(big, 41) and not has_distinct(big, 42)

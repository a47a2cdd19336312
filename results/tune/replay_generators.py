"""The generators of the paired replays in results/tune (README.md there): the shipped Contact-GraspNet with
one setting changed, importable by `pickplace replay --generator replay_generators:Name` with this folder on
PYTHONPATH."""
from grasping.contact_graspnet.inference import ContactGraspNetGenerator


def _make(**kw):
    class G:
        def __init__(self):
            self.g = ContactGraspNetGenerator.from_checkpoint(None, **kw)

        def predict(self, *a, **k):
            return self.g.predict(*a, **k)
    return G


Keep150 = _make(keep_best=150)


def _centred(w, scale):
    """Scores times (1 + w exp(-d / scale)) / (1 + w), d = distance [m] of the pad centre from the centroid of
    the target's (segment 0) points: a preference for grasps near the middle of what is seen."""
    import dataclasses
    import numpy as np
    from grasping.gripper import BASELINE_DEPTH

    class G:
        def __init__(self):
            self.g = ContactGraspNetGenerator.from_checkpoint(None)

        def predict(self, points_C, segments=None, seed=0, up_C=None):
            gs = self.g.predict(points_C, segments, seed=seed, up_C=up_C)
            if segments is None or not len(gs):
                return gs
            pts = np.asarray(points_C)[np.asarray(segments) == 0]
            pts = pts[np.all(np.isfinite(pts), axis=1)]
            if not len(pts):
                return gs
            c = pts.mean(axis=0)
            pad = gs.X[:, :3, 3] + BASELINE_DEPTH * gs.X[:, :3, 2]
            d = np.linalg.norm(pad - c, axis=1)
            f = (1 + w * np.exp(-d / scale)) / (1 + w)
            return dataclasses.replace(gs, scores=gs.scores * f).sorted_by_score()
    return G


Centre1 = _centred(1.0, 0.04)

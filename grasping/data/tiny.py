"""A tiny end-to-end dataset (a dozen coarsely annotated objects, a scene or two) for tests and smoke runs.

    python -m grasping.data.tiny OUT_FOLDER     # then: python -m grasping.train --config grasping/configs/tiny.yaml
"""

from __future__ import annotations

import sys
from pathlib import Path

from grasping.data.annotate import annotate_cached
from grasping.data.objects import object_id
from grasping.data.scenes import generate_dataset

TINY_ANNOTATION = {"n_samples": 300, "n_approach": 6}


def make_tiny_dataset(out: str | Path, cache: str | Path, n_objects: int = 12, n_scenes: int = 1,
                      n_views: int = 2, n_store: int = 4096, split: str = "train", seed: int = 0) -> Path:
    """Annotate objects 0..n_objects-1 of ``split`` into ``cache`` (coarsely) and write a dataset to ``out``."""
    for i in range(n_objects):
        annotate_cached(object_id(split, i), cache, **TINY_ANNOTATION)
    generate_dataset(Path(out), split=split, n_objects=n_objects, n_scenes=n_scenes, n_views=n_views, seed=seed,
                     cache=cache, executor="serial", workers=1, n_store=n_store)
    return Path(out)


if __name__ == "__main__":
    target = Path(sys.argv[1] if len(sys.argv) > 1 else ".cache/grasping/datasets/tiny")
    make_tiny_dataset(target, target.parent.parent / "tiny_cache")
    print(target)

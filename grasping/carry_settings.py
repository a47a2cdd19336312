"""Write the inference settings a Contact-GraspNet checkpoint carries.

    python -m grasping.carry_settings CHECKPOINT [--local-regions] [--width-quantile 0.9] [--norm-statistics view] ...

A checkpoint carries the :class:`~grasping.contact_graspnet.settings.InferenceConfig` it is meant to run with
(``metadata["inference"]``); ``ContactGraspNetGenerator.from_checkpoint`` starts from it, and so do pickplace's
scenarios and the evaluations. This replaces the fields given on the command line (every InferenceConfig field
has its option, as in ``grasping.evaluate``), keeps the others, re-signs the file and replaces it atomically;
without options it prints what the checkpoint carries. ``grasping.calibrate`` writes the two score thresholds.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from grasping.contact_graspnet.settings import (
    InferenceConfig,
    add_inference_arguments,
    checkpoint_inference,
    inference_arguments,
)
from grasping.files import replace_atomically


def carry_settings(checkpoint: str | Path, **settings) -> InferenceConfig:
    """The settings ``checkpoint`` carries with ``settings`` (InferenceConfig fields) replaced, written into it
    (unchanged file when none are given); bad names or values are a ValueError naming the file and field."""
    from grasping.contact_graspnet.checkpoint import save_checkpoint
    from grasping.contact_graspnet.model import ContactGraspNet

    path = Path(checkpoint)
    model = ContactGraspNet.from_checkpoint(path)
    metadata = dict(model.metadata)
    carried = checkpoint_inference(metadata, where=f"{path}: inference.")
    if not settings:
        return carried
    new = InferenceConfig.from_dict(settings, base=carried, where=f"{path}: ")
    metadata["inference"] = new.to_dict()
    replace_atomically(path, lambda tmp: save_checkpoint(model, tmp, metadata))
    return new


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m grasping.carry_settings", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checkpoint")
    add_inference_arguments(p)
    a = p.parse_args(argv)
    try:
        config = carry_settings(a.checkpoint, **inference_arguments(a))
    except (FileNotFoundError, ValueError) as e:
        raise SystemExit(str(e)) from None
    print(json.dumps(config.to_dict(), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

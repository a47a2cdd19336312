"""Shared fixtures of the grasping tests: a small network configuration and synthetic clouds."""

import numpy as np
import pytest
import torch

from grasping.contact_graspnet.model import ContactGraspNetConfig, SetAbstractionConfig
from grasping.synthetic import table_top_cloud


def _small_config(**overrides) -> ContactGraspNetConfig:
    """A narrow, shallow variant of the paper's network for fast tests."""
    kwargs = dict(
        n_points=1024,
        set_abstraction=(
            SetAbstractionConfig(256, (0.02, 0.04, 0.08), (8, 16, 32), ((16, 32), (16, 32), (32, 32))),
            SetAbstractionConfig(64, (0.04, 0.08, 0.16), (16, 16, 32), ((32, 64), (32, 64), (32, 64))),
            SetAbstractionConfig(16, (0.08, 0.16, 0.32), (8, 8, 16), ((64,), (64,), (64,))),
        ),
        global_mlp=(64, 128),
        fp_mlps=((64,), (64,), (64, 64)),
        head_hidden=32,
        head_dropout=0.0,
    )
    kwargs.update(overrides)
    return ContactGraspNetConfig(**kwargs)


@pytest.fixture(autouse=True)
def _seeded_single_thread():
    """Seed, and run torch on one thread: these small workloads gain nothing from a second one, and one
    thread keeps them fast when other processes share the two cores."""
    torch.manual_seed(0)
    np.random.seed(0)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="session")
def scene_cloud():
    """The 20000-point benchmark table-top cloud (camera frame)."""
    return table_top_cloud(n_points=20000, seed=0)


def _randomise_batch_norm(model: torch.nn.Module, seed: int = 0) -> None:
    """Give every batch norm non-trivial running statistics and affine parameters."""
    g = torch.Generator().manual_seed(seed)
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm1d):
            n = m.num_features
            m.running_mean.copy_(torch.rand(n, generator=g) * 0.2 - 0.1)
            m.running_var.copy_(torch.rand(n, generator=g) * 1.5 + 0.5)
            m.weight.data.copy_(torch.rand(n, generator=g) + 0.5)
            m.bias.data.copy_(torch.rand(n, generator=g) * 0.2 - 0.1)


@pytest.fixture
def small_config():
    """Factory of a small network configuration (keyword overrides allowed)."""
    return _small_config


@pytest.fixture
def randomise_batch_norm():
    """Function that randomises the batch-norm statistics of a module."""
    return _randomise_batch_norm


class _Payload:
    """Pickled, it would run ``touch MARKER`` when unpickled."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        import os
        return os.system, (f"touch {self.marker}",)


@pytest.fixture
def pickled_payload(tmp_path):
    """(object whose unpickling would create a file, that file's path)."""
    marker = tmp_path / "pwned"
    return _Payload(marker), marker


import numpy as np
import pytest

from multiarm_sca.scene import load_scene


@pytest.fixture(scope="session")
def panda_pair():
    return load_scene("panda-pair")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)

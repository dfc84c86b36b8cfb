import numpy as np
import pytest

import cuniform


@pytest.fixture(scope="session")
def car():
    """The paper's car on the coarse grid (fast to build)."""
    return cuniform.Vehicle.builtin("ks-coarse")


@pytest.fixture(scope="session")
def bank(car):
    return cuniform.Bank.uniform(car, 1000, seed=1)


@pytest.fixture
def ctl(car, bank):
    c = cuniform.Controller("cu_mppi", vehicle=car, bank=bank, samples=300, cu_samples=300, seed=3)
    c.set_obstacles(np.array([[2.0, 0.3, 0.4]]), origin=(-2.0, -4.0), size=(10.0, 8.0))
    c.set_goal((5.0, 0.0, 0.0))
    return c

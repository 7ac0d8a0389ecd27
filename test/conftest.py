from __future__ import annotations

import pytest

from ehfls_ros.core.config import load_controllers, load_experiment, load_rig


@pytest.fixture(scope="session")
def ideal_rig():
    return load_rig("ideal")


@pytest.fixture(scope="session")
def real_rig():
    return load_rig("rig")


@pytest.fixture(scope="session")
def experiment():
    return load_experiment()


@pytest.fixture(scope="session")
def gains():
    return load_controllers()

import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture
def small_disk():
    """Config fields for a light payload that suits any N used in the tests."""

    def fields(n: int, **extra):
        base = {"n_robots": n, "payload_size": max(0.4, 0.3 + 0.04 * n), "payload_mass": 0.25 * n}
        base.update(extra)
        return base

    return fields

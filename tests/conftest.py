import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(autouse=True, scope="session")
def sb3_logs_in_pytest_tmp(tmp_path_factory):
    """SB3's ``learn`` without a log folder makes an empty ``SB3-<time>`` directory in the
    system's temp dir on every call; the suite's go under pytest's own temp dir."""
    os.environ["SB3_LOGDIR"] = str(tmp_path_factory.mktemp("sb3"))


@pytest.fixture
def small_disk():
    """Config fields for a light payload that suits any N used in the tests."""

    def fields(n: int, **extra):
        base = {"n_robots": n, "payload_size": max(0.4, 0.3 + 0.04 * n), "payload_mass": 0.25 * n}
        base.update(extra)
        return base

    return fields

"""TorchRL's ``PettingZooWrapper`` as a client, with the real package (docs/frameworks.md)."""

import pytest

torch = pytest.importorskip("torch", reason="torch is not installed")
pytest.importorskip("torchrl", reason="TorchRL is not installed (pip install -e '.[clients]')")

from torchrl.envs.libs.pettingzoo import PettingZooWrapper  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

import transport_env  # noqa: E402
from transport_env.task import REWARD_TERMS  # noqa: E402


def test_out_of_the_box_check_env_specs_and_rollout_200():
    env = PettingZooWrapper(env=transport_env.parallel_env(n_robots=4))
    check_env_specs(env)
    td = env.rollout(200)
    assert td.batch_size == torch.Size([200])
    assert td["robot", "observation"].shape == (200, 4, 7)
    info = td["next", "robot", "info"]
    assert set(info.keys()) == {f"reward_{t}" for t in REWARD_TERMS} | {"termination_code"}
    # The reward terms travel per agent and add up to the shared reward.
    terms = torch.stack([info[f"reward_{t}"] for t in REWARD_TERMS]).sum(0)
    torch.testing.assert_close(terms, td["next", "robot", "reward"].squeeze(-1), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("return_state", [False, True])
def test_rollout_runs_across_resets(return_state):
    env = PettingZooWrapper(env=transport_env.parallel_env(n_robots=4, max_cycles=50),
                            return_state=return_state)
    check_env_specs(env)
    td = env.rollout(200, break_when_any_done=False)
    done = td["next", "done"].squeeze(-1)
    assert done.nonzero().squeeze(-1).tolist() == [49, 99, 149, 199]  # four 50-step episodes
    assert td["next", "robot", "truncated"][done].all()
    assert not td["next", "robot", "terminated"].any()
    # Each reset draws a new random layout: the episodes start from different observations.
    starts = td["robot", "observation"][[0, 50, 100, 150]]
    assert all(not torch.equal(starts[0], s) for s in starts[1:])
    if return_state:
        assert td["state"].shape == (200, len(transport_env.state_fields(4)))
        assert torch.isfinite(td["state"]).all()

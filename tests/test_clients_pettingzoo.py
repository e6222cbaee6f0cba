"""PettingZoo as a client: the whole ``pettingzoo.test`` suite, unshimmed, the registry,
``max_cycles``, ``render_mode="human"`` and infos that wrappers and tensor libraries can use.

``parallel_api_test``, ``parallel_seed_test`` and ``api_test`` (the AEC form) run at
several N in ``test_env_api.py``; the rest of the suite runs here.
"""

import functools
import os
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pettingzoo
import pytest
from pettingzoo.test import max_cycles_test, render_test, seed_test, state_test

import transport_env
from transport_env import TERMINATION_CODES, TERMINATION_REASONS, ConfigError
from transport_env.task import REWARD_TERMS, info_reward_terms, termination_name

SMALL = {"n_robots": 3, "payload_size": 0.42, "payload_mass": 0.75}


def test_max_cycles_test_on_the_module_itself():
    # PettingZoo's test calls transport_env.parallel_env(max_cycles=4) and .env(max_cycles=4)
    # with every other field at its default.
    max_cycles_test(transport_env)


def test_max_cycles_wins_over_duration_s():
    env = transport_env.parallel_env(**SMALL, duration_s=1.0, max_cycles=7)
    assert env.config.max_steps == 7
    env.reset(seed=0)
    steps = 0
    while env.agents:
        _, _, term, trunc, _ = env.step({a: np.zeros(3) for a in env.agents})
        steps += 1
    assert steps == 7 and all(trunc.values()) and not any(term.values())
    # Without max_cycles, duration_s rules: 1.0 s at the default 10 ms control period.
    assert transport_env.parallel_env(**SMALL, duration_s=1.0).config.max_steps == 100


@pytest.mark.parametrize("bad", [0, -3, 2.5, True, "10"])
def test_bad_max_cycles_is_refused_by_name(bad):
    with pytest.raises(ConfigError, match="max_cycles"):
        transport_env.parallel_env(**SMALL, max_cycles=bad)


def test_seed_test_aec():
    seed_test(functools.partial(transport_env.env, **SMALL, duration_s=0.3), num_cycles=40)


def test_state_test():
    state_test(transport_env.env(**SMALL, duration_s=0.3),
               transport_env.parallel_env(**SMALL, duration_s=0.3), num_cycles=20)


def test_render_test_headless(monkeypatch):
    """Without a display, "human" is accepted at construction, left out of render_modes,
    and the rgb_array frames pass PettingZoo's checks."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    env_fn = functools.partial(transport_env.env, **SMALL, duration_s=0.3)
    render_test(env_fn)
    env = transport_env.parallel_env(**SMALL, render_mode="human")
    assert env.metadata["render_modes"] == ["rgb_array"]
    env.reset(seed=0)
    with pytest.raises(RuntimeError, match="needs a display.*rgb_array") as caught:
        env.render()
    # Our message only: no chained traceback from GLFW or MuJoCo.
    assert caught.value.__cause__ is None and caught.value.__context__ is None


def test_unknown_render_mode_is_refused_by_name():
    with pytest.raises(ConfigError, match="render_mode"):
        transport_env.parallel_env(**SMALL, render_mode="ansi")


@pytest.mark.skipif(shutil.which("xvfb-run") is None, reason="needs Xvfb (apt-get install xvfb xauth)")
def test_render_test_with_a_display_opens_a_real_viewer():
    """Under a virtual X display, render_test also runs "human": MuJoCo's viewer opens and
    follows the episode. A subprocess, because GLFW must not start inside pytest's process."""
    script = textwrap.dedent(f"""
        import functools
        from pettingzoo.test import render_test
        import transport_env

        env = transport_env.parallel_env(**{SMALL!r}, render_mode="human")
        assert env.metadata["render_modes"] == ["human", "rgb_array"], env.metadata
        env.reset(seed=0)
        assert env.render() is None
        assert env._renderer.is_running()
        env.step({{a: env.action_space(a).sample() for a in env.agents}})
        assert env.render() is None
        env.close()
        render_test(functools.partial(transport_env.env, **{SMALL!r}, duration_s=0.3))
        print("viewer ok")
    """)
    environ = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    out = subprocess.run(["xvfb-run", "-a", sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=240, env=environ)
    assert out.returncode == 0 and "viewer ok" in out.stdout, out.stdout + out.stderr


def test_pettingzoo_make_finds_the_env_by_its_versioned_name():
    default = pettingzoo.make("parallel", transport_env.ENV_ID)  # every field at its default
    default.reset(seed=0)
    assert default.config == transport_env.TransportConfig()
    env = pettingzoo.make("parallel", transport_env.ENV_ID, **SMALL)
    assert isinstance(env, transport_env.TransportEnv)
    assert env.config.n_robots == 3 and env.metadata["name"] == transport_env.ENV_ID
    aec = pettingzoo.make("aec", transport_env.ENV_ID, **SMALL, max_cycles=5)
    assert aec.unwrapped.config.max_steps == 5
    # The unversioned name resolves to the newest version, as PettingZoo documents.
    assert isinstance(pettingzoo.make("parallel", "transport", **SMALL), transport_env.TransportEnv)


def test_each_agent_gets_its_own_info_dict():
    env = transport_env.parallel_env(**SMALL)
    _, reset_infos = env.reset(seed=0)
    step_infos = env.step({a: np.zeros(3) for a in env.agents})[4]
    for infos in (reset_infos, step_infos):
        assert len({id(info) for info in infos.values()}) == len(env.possible_agents)
        before = {a: dict(info) for a, info in infos.items()}
        infos["robot_0"]["terminal_observation"] = np.ones(7)
        infos["robot_0"]["reward_speed"] = -99.0
        for agent in ("robot_1", "robot_2"):
            assert infos[agent] == before[agent]


def test_infos_are_flat_numbers_with_the_same_keys_at_reset_and_step():
    env = transport_env.parallel_env(**SMALL, max_cycles=3)
    _, reset_infos = env.reset(seed=0)
    keys = [f"reward_{t}" for t in REWARD_TERMS] + ["termination_code"]
    rng = np.random.default_rng(0)
    while env.agents:
        _, rewards, _, _, infos = env.step({a: rng.uniform(-1, 1, 3) for a in env.agents})
        for agent, info in infos.items():
            assert list(info) == list(reset_infos[agent]) == keys
            assert all(isinstance(v, int | float) and not isinstance(v, bool) for v in info.values())
            assert sum(info_reward_terms(info).values()) == pytest.approx(rewards[agent], abs=1e-12)
            assert info["termination_code"] == 0 and env.termination_reason is None


def test_termination_codes_name_every_reason():
    assert TERMINATION_CODES[None] == 0
    # The code is 1 + the reason's place in TERMINATION_REASONS (vector envs compute it so).
    assert TERMINATION_CODES["tip_over"] == 1 and TERMINATION_CODES["payload_drop"] == 2
    assert all(TERMINATION_CODES[r] == 1 + i for i, r in enumerate(TERMINATION_REASONS))
    assert sorted(TERMINATION_CODES.values()) == list(range(len(TERMINATION_REASONS) + 1))
    for name, code in TERMINATION_CODES.items():
        assert termination_name(code) == name
    with pytest.raises(ValueError, match="termination_code"):
        termination_name(len(TERMINATION_REASONS) + 1)

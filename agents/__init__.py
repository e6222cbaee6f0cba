"""Learned agents for transport_v3 (PPO with one shared policy), laid out by engine.

Shared by both engines:

    train_config.py     TrainConfig and TrainResult: what defines a ``transport train`` run
    config_source.py    ConfigSource: each training episode's TransportConfig from its seed
    memory.py           agent-side memory: integrals of a robot's own velocity error,
                        appended to its observation (in training and in every policy)
    critic_features.py  what the centralised (team) critic sees, from the global state
    residual.py         the residual on the adaptive law: its spec and its controller
    input_scale.py      the fixed scaling of every network input
    progress.py         the tqdm bar of timesteps trained
    seed_stats.py       success and speed error across training seeds, with 95% intervals
    curves.py           a run's training curves as one PNG

    sb3/                stable-baselines3, the default engine: ``train`` (``transport
                        train``), ``vec_env`` (BatchedVecEnv on mujoco.batch), ``networks``
                        (scaled inputs, the team critic), ``callbacks``, and the policies
                        ``policy`` (``ppo:PATH``) and ``residual_policy`` (``residual:PATH``)
    rllib/              RLlib's new API stack (the rllib extra): ``env``
                        (TransportMultiAgentEnv), ``train`` (``--engine rllib``) and
                        ``policy`` (``rllib:PATH``)
    models/             the shipped models, ``ppo.zip`` and ``residual.zip``
    recipes/            the scripts and configs that trained them

Nothing here is imported by ``transport_env``; importing this package imports nothing.
"""

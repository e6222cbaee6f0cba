"""Learned agents for transport_v3 (PPO with one shared policy).

    config_source.py    ConfigSource: each training episode's TransportConfig from its seed
    batched_vec_env.py  BatchedVecEnv, the SB3 VecEnv on mujoco.batch (one slot per
                        robot, seeding, staggering, episode infos); ScaledReward
    memory.py       agent-side memory: integrals of a robot's own velocity error,
                    appended to its observation (used in training and in PPOPolicy)
    networks.py     the fixed observation scaling in front of the MLPs
    callbacks.py    reward-term logging, evaluation against the reference, time accounting
    train.py        TrainConfig and train(): ``transport train``
    ppo_policy.py   PPOPolicy: a saved model as a transport_env.Policy (``ppo:PATH``)
    rllib_env.py    TransportMultiAgentEnv, the env as an RLlib MultiAgentEnv (rllib extra)
    rllib_train.py  ``transport train --engine rllib``: PPO on RLlib's new API stack
    rllib_policy.py RLlibPolicy: an RLlib checkpoint as a transport_env.Policy (``rllib:PATH``)

Nothing here is imported by ``transport_env``; importing this package imports nothing.
"""

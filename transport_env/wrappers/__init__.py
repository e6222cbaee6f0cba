"""Small adapters for RL frameworks that need one (docs/frameworks.md).

Each module imports its framework at the top, so import the module you use
(``transport_env.wrappers.supersuit``, ``transport_env.wrappers.benchmarl``);
``import transport_env`` imports none of them.
"""

"""Learned agents for transport_v0 (PPO with one shared policy)."""

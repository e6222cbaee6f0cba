"""Analytic controllers for transport_v0; each implements ``transport_env.Policy``."""

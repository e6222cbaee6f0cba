"""Analytic controllers for transport_v3; each implements ``transport_env.Policy``."""

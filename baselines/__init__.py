"""Analytic controllers for transport_v2; each implements ``transport_env.Policy``."""

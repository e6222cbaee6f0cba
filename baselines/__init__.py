"""Analytic controllers for transport_v1; each implements ``transport_env.Policy``."""

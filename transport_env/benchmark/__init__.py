"""The benchmark around the env: named scenarios, episode metrics, the evaluation harness,
policy comparisons and reports, their plots, throughput benchmarks and the soak.

Nothing in the env core (``transport_env``) imports this at import time; ``transport``
(``transport_env.cli``) is its command line.
"""

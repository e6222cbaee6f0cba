# transport_v3 as a BenchMARL task (transport_env.wrappers.benchmarl.TransportTask).
# Every key is a keyword argument of transport_env.parallel_env: TransportConfig fields,
# and max_cycles, the episode length in control steps (10 ms each by default).
n_robots: 4
max_cycles: 500

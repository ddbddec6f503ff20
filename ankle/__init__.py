"""The command layer: the `ankle` command line and the workflows it runs (simulate, calibrate,
compare, sweeps, benchmarks, the sensing commands, deploy/emulate/review).

The top floor: it may import every library package (configs, sensing, envs, agents, hardware)
and nothing imports it.
"""

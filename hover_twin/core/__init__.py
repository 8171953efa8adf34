"""The per-period core: sensor, actuator shim, fault checks and the loops that call MuJoCo, compiled.

Every driver (a single run, a batch of runs in threads, a sweep, a Dask worker) calls the same
compiled functions, so a run gives the same numbers bit for bit wherever it runs.
"""

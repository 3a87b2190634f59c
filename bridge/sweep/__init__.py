"""Sweeps and optimisation of the gait over many dry runs, on a Dask cluster (local by default).

- `bridge.sweep.design`: the sweep file (GRID.toml): a grid or a random design of gait and scene parameters, each
  point run under perturbation cases; every run a `RunSpec` with a stable id;
- `bridge.sweep.worker`: one run in its own process (its own PyBullet client), with a wall-time limit;
- `bridge.sweep.store`: the output folder (results.csv, attempts.jsonl, sweep.json): what is done, for resume;
- `bridge.sweep.engine`: the Dask client (an embedded LocalCluster, or `--address` of an existing scheduler),
  retries of failed and hung runs, the progress bar;
- `bridge.sweep.plots`: speed maps and fall regions;
- `bridge.sweep.optimise`: the robust gait optimiser (Optuna), the model prediction as its first stage.

docs/sweep.md says why Dask and how to use a cluster.
"""

"""Layer 5, the study layer: what the command line runs, in rooms that import one way.

Lowest first; each room imports only the rooms before it (and core, control, learn, envs):

* ``metrics``: what the studies measure (t-intervals, capture rates, path distances, the fitted
  circle, the shape of a Q table), below both the studies and their reports;
* ``runs/``: how a long run survives: jobs, output folders, checkpoints, validation;
* ``pipeline/``: training one technique in one mode (driver, techniques, the work a job counts);
* ``reports/``: every markdown and figure writer, from saved results alone, with one formatting module;
* ``studies/``: reproduce, seeds, compare, sweep, regimes, fidelity, play: each computes its
  results.json, then calls its report;
* ``bench/``: the only place that measures time: speed benchmarks, first run, the time estimate.

``tests/test_layers.py`` checks the order and that no import cycle exists. (The top-level
``experiments/`` folder is another thing: scripts of one-off measurements that use this layer.)
"""

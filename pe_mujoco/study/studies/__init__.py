"""The studies the command line runs: reproduce, seeds (reproduce --seeds), compare, sweep,
regimes, fidelity (``pe-mujoco models``) and play. Each computes its results (results.json,
summary.json) and then calls its writer in ``study.reports``; none writes prose itself. May import
``study.metrics``, ``runs``, ``pipeline`` and ``reports`` (plus core, control, learn, envs), never
``bench``."""

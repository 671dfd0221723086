"""Training one technique in one mode: the driver (phase 1, stages 1 and 2, the reward-based GA,
each checkpointed), the techniques' names, labels and keys, and the work a training counts from its
configuration. May import ``study.metrics`` and ``study.runs`` (plus core, control, learn, envs)."""

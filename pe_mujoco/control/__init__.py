"""Layer 2: ways to steer. The TSK fuzzy controller, the Q(lambda) grids and lookup-table policy,
every policy with one batched call, batched games between two policies, saved policy files."""

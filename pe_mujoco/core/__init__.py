"""Layer 1: the game itself. Parameters of record (config), geometry and the rules of a period,
the batched game, the kinematic and physics simulators, the MJCF scene, file I/O."""

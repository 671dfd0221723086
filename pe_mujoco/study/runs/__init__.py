"""How a long run survives: jobs on a local pool or Ray, resumable and fingerprinted (``jobs``),
output folders with their lock and the moving aside of earlier outputs (``outdir``), checkpoints
(``checkpoint``) and the checks made before any work starts (``validation``). May import only
``study.metrics`` of the study layer (plus core, control, learn, envs)."""

"""The only room that measures time: the speed benchmarks of the simulators and environments
(``speed``, ``envs``), the first run's compile check (``first_run``) and a study's time estimate
(``estimate``). The last room: it may import every other room of the study layer (plus core,
control, learn, envs), and none imports it."""

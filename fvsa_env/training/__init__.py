"""Training: the loops that produced the shipped controllers, as modules with a command line.

| module | trains | run with |
|---|---|---|
| :mod:`.dagger` | ``student-waypoint`` (the shipped ``learned``): DAgger on the planner's expert | ``python -m fvsa_env.training.dagger`` |
| :mod:`.ppo_dnu` | ``ppo-dnu``: PPO of the Δν set-network residual on every preset at once | ``python -m fvsa_env.training.ppo_dnu`` |
| :mod:`.residual` | an SB3 residual (PPO or SAC, central or shared) on one preset, as ``ppo-dnu-pentagon`` was | ``python -m fvsa_env.training.residual`` |
| :mod:`.ship` | ``--ship``: a run's best checkpoint into the package's models | |

Each keeps the checkpoint with the best success on the validation fields (never the
evaluation fields of the benchmark) and writes its sidecar, so every entry point that takes
a controller name runs it (``learned=PATH``). The layer above the benchmark: these modules
use the benchmark's episode runner for their validation curves.
"""

"""FVSA as a BenchMARL task: the co-leaders of ``fvsa_env.parallel_env`` learn their Δν
residuals with any of BenchMARL's algorithms (MAPPO by default), through TorchRL's
``PettingZooWrapper``.

    pip install benchmarl            # brings torchrl, hydra-core (not in the project's extras)
    python examples/benchmarl_task.py --frames 6000 --algorithm mappo

The task keeps the fixed agent set of the parallel env (every formation, ``random``
included: inactive agents observe the padding block and their actions are ignored) and its
flat numeric infos (``is_success``, ``collided``, ``active``), which BenchMARL logs per group.
Output goes into ``--out`` (BenchMARL's experiment folder with its checkpoints and CSV logs).
"""

from __future__ import annotations

import argparse
import copy
from pathlib import Path
from typing import Any

from benchmarl.environments.common import Task, TaskClass
from torchrl.data import Composite
from torchrl.envs import EnvBase, PettingZooWrapper

import fvsa_env

#: The task's defaults: the parallel env's keyword arguments (any of FVSAEnv's) and max_cycles.
DEFAULT_CONFIG: dict[str, Any] = {
    "formation": "pentagon",
    "field": "sparse",
    "max_cycles": 200,
}


class FVSAClass(TaskClass):
    """The BenchMARL task class: builds the TorchRL env from the task config."""

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed, device):
        config = copy.deepcopy(self.config)
        return lambda: PettingZooWrapper(
            fvsa_env.parallel_env(**config),
            return_state=True,
            device=device,
            seed=seed,
            use_mask=False,
        )

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_render(self, env: EnvBase) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        return int(self.config.get("max_cycles", fvsa_env.MAX_EPISODE_STEPS))

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return env.group_map

    def _only(self, env: EnvBase, keep: str) -> Composite:
        spec = env.observation_spec.clone()
        for group in self.group_map(env):
            for key in list(spec[group].keys()):
                if key != keep:
                    del spec[group][key]
        if "state" in spec.keys():
            del spec["state"]
        return spec

    def observation_spec(self, env: EnvBase) -> Composite:
        return self._only(env, "observation")

    def info_spec(self, env: EnvBase) -> Composite:
        return self._only(env, "info")

    def state_spec(self, env: EnvBase) -> Composite:
        return Composite({"state": env.observation_spec["state"].clone()})

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec

    def action_mask_spec(self, env: EnvBase):
        return None

    @staticmethod
    def env_name() -> str:
        return "fvsa"


class FVSATask(Task):
    """BenchMARL's enum of FVSA tasks (one: the formation on random obstacle fields)."""

    FORMATION = None

    @staticmethod
    def associated_class():
        return FVSAClass


def make_experiment(frames: int, algorithm: str, out: Path, seed: int = 0, **task_kwargs: Any):
    """A BenchMARL ``Experiment`` on the FVSA task with a small on-policy budget."""
    from benchmarl.algorithms import IppoConfig, MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    algo = {"mappo": MappoConfig, "ippo": IppoConfig}[algorithm].get_from_yaml()
    exp = ExperimentConfig.get_from_yaml()
    batch = min(frames, 2000)
    exp.sampling_device = exp.train_device = exp.buffer_device = "cpu"
    exp.max_n_frames = frames
    exp.on_policy_collected_frames_per_batch = batch
    exp.on_policy_n_envs_per_worker = 1
    exp.on_policy_n_minibatch_iters = 1
    exp.on_policy_minibatch_size = min(400, batch)
    exp.evaluation = False
    exp.render = False
    exp.loggers = ["csv"]
    exp.create_json = False
    exp.checkpoint_at_end = True
    exp.save_folder = str(out)
    out.mkdir(parents=True, exist_ok=True)
    task = FVSATask.FORMATION.get_task(config={**DEFAULT_CONFIG, **task_kwargs})
    model = MlpConfig.get_from_yaml()
    return Experiment(
        task=task,
        algorithm_config=algo,
        model_config=model,
        critic_model_config=copy.deepcopy(model),
        seed=seed,
        config=exp,
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=6000, help="environment steps in total")
    ap.add_argument("--algorithm", choices=["mappo", "ippo"], default="mappo")
    ap.add_argument("--formation", default="pentagon")
    ap.add_argument("--field", default="sparse")
    ap.add_argument("--out", type=Path, default=Path("runs/benchmarl"))
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    kw = {"formation": args.formation, "field": args.field}
    if args.formation == "random":
        kw["n_agents"] = 6
    experiment = make_experiment(args.frames, args.algorithm, args.out, args.seed, **kw)
    experiment.run()
    print(
        f"BenchMARL {args.algorithm} on FVSA ({args.formation}/{args.field}): "
        f"{experiment.total_frames} frames, {experiment.n_iters_performed} iterations; "
        f"wrote {experiment.folder_name}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Train an exploration policy with RLlib (PPO) on ``UsarParallelEnv``, on a Ray cluster.

Each RLlib env runner (a Ray actor) owns one env, and so one world: its own world server and
robot agents launched on the runner's node with their own Zenoh router on a free loopback
port, so runners never share keys and a world's traffic never leaves its node. The env is
PettingZoo's parallel API wrapped by RLlib's ``ParallelPettingZooEnv``; one policy is shared by
every robot. The network reads the observation's 4-channel map (a small CNN), the goal
candidates (an MLP per candidate, so a score per candidate) and the robot's pose, and masks
the candidates that are not there (``action_mask``).

Each env runner reserves its world's CPUs (1.5 for the default 2 robots, training profile),
so a node of 2 CPUs holds one. Smoke run (the ``ray`` extra; a local cluster is started when
none is given)::

    python examples/rllib_train.py --iterations 2 --env-runners 1 --out runs/rllib
    python examples/rllib_train.py --iterations 2 --env-runners 2 --num-cpus 3 --out runs/rllib

On a cluster (docs/ray.md)::

    python examples/rllib_train.py --address HEAD_HOST:6379 --env-runners 8 --iterations 100

It prints one line per iteration and, last, ``env_steps_per_s=... episodes_per_h=...
checkpoint=<dir>``. Env steps are the env's ``step`` calls (a macro decision of one or more
robots each), counted by RLlib over the whole run, divided by the wall time of the
iterations.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]


def make_env(env_config: dict[str, Any]) -> Any:
    """One env runner's env: a world of its own, seeded by the runner's index."""
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    from usar_swarm.apps.policy import UsarParallelEnv

    runner = int(getattr(env_config, "worker_index", 0))
    vector = int(getattr(env_config, "vector_index", 0))
    index = runner * 100 + vector
    out = Path(env_config["out"]) / "worlds" / f"runner{runner}-{vector}"
    cfg = world_config(
        env_config, {"run.out_dir": str(out), "run.seed": env_config["seed"] + index}
    )
    return ParallelPettingZooEnv(UsarParallelEnv(cfg, max_episode_s=env_config["episode_s"]))


def world_config(env_config: dict[str, Any], overrides: dict[str, Any] | None = None) -> Any:
    """The world an env runs: the config file under the profile, lockstep, a short range."""
    from usar_swarm.base.config.profiles import load_config_with_profile

    return load_config_with_profile(
        env_config["config"],
        profile=env_config["profile"],
        overrides={
            "run.mode": "lockstep",  # episodes are the same under any load
            # A short mapping range: an episode needs several decisions in a 12 x 12 m world
            "agent.mapping.max_range_m": env_config["range_m"],
            "agent.mapping.no_return_range_m": env_config["range_m"],
            **(overrides or {}),
        },
    )


def policy_module() -> type:
    """The RLModule class (built here so that the module imports without torch)."""
    import torch
    from ray.rllib.core.columns import Columns
    from ray.rllib.core.rl_module.apis import ValueFunctionAPI
    from ray.rllib.core.rl_module.torch import TorchRLModule
    from torch import nn

    class UsarNet(TorchRLModule, ValueFunctionAPI):
        """Map CNN + pose -> a context; each candidate (x, y, gain, cost) scored with it."""

        def setup(self) -> None:
            space = self.observation_space
            channels, rows, cols = space["map"].shape
            width = int(self.model_config.get("width", 32))
            self.cnn = nn.Sequential(
                nn.Conv2d(channels, 8, 3, padding=1),
                nn.ReLU(),
                nn.Conv2d(8, 16, 3, stride=2, padding=1),
                nn.ReLU(),
                nn.AdaptiveAvgPool2d(2),
                nn.Flatten(),
            )
            self.context = nn.Sequential(nn.Linear(16 * 4 + 3, width), nn.ReLU())
            self.candidate = nn.Sequential(nn.Linear(4 + width, width), nn.ReLU())
            self.score = nn.Linear(width, 1)
            self.value = nn.Linear(width, 1)

        def _context(self, obs: dict[str, Any]) -> Any:
            pose = obs["pose"].float()
            scale = pose.new_tensor([0.1, 0.1, 1.0])  # metres to tens of metres
            return self.context(torch.cat([self.cnn(obs["map"].float()), pose * scale], -1))

        def _forward(self, batch: dict[str, Any], **kwargs: Any) -> dict[str, Any]:
            obs = batch[Columns.OBS]
            ctx = self._context(obs)
            cands = obs["candidates"].float()
            k = cands.shape[1]
            pose = obs["pose"].float()[:, None, :2]
            rel = torch.cat([(cands[..., :2] - pose) * 0.1, cands[..., 2:] * 0.1], -1)
            h = self.candidate(torch.cat([rel, ctx[:, None, :].expand(-1, k, -1)], -1))
            logits = self.score(h).squeeze(-1)
            mask = obs["action_mask"].float()
            logits = logits + torch.clamp(torch.log(mask), min=-1e9)
            return {Columns.ACTION_DIST_INPUTS: logits, Columns.EMBEDDINGS: ctx}

        def compute_values(self, batch: dict[str, Any], embeddings: Any = None) -> Any:
            if embeddings is None:
                embeddings = self._context(batch[Columns.OBS])
            return self.value(embeddings).squeeze(-1)

    return UsarNet


def build(args: argparse.Namespace) -> Any:
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.tune.registry import register_env

    from usar_swarm.apps.ray_cluster import world_cpus

    register_env("usar", make_env)
    env_config = {
        "config": str(Path(args.config).resolve()),
        "profile": args.profile,
        "out": str(Path(args.out).resolve()),
        "seed": args.seed,
        "episode_s": args.episode_s,
        "range_m": args.range_m,
    }
    robots = world_config(env_config).robots.count
    # An env runner steers a world of 1 + robots processes launched beside it (not Ray tasks
    # of their own): it reserves their CPUs, as a trial's task does
    cpus = args.cpus_per_runner or world_cpus(robots, args.profile)
    return (
        PPOConfig()
        .environment("usar", env_config=env_config, disable_env_checking=True)
        .env_runners(
            num_env_runners=args.env_runners,
            num_envs_per_env_runner=1,
            num_cpus_per_env_runner=cpus,
            rollout_fragment_length="auto",
            sample_timeout_s=1800.0,
        )
        # Under load a runner's world takes long to start and its replies come slowly: late
        # is not dead (a runner that died is still restarted)
        .fault_tolerance(
            env_runner_health_probe_timeout_s=600.0, env_runner_restore_timeout_s=1800.0
        )
        .reporting(metrics_episode_collection_timeout_s=600.0)
        .multi_agent(
            policies={"shared"},
            policy_mapping_fn=lambda agent_id, episode, **kw: "shared",
        )
        .rl_module(
            rl_module_spec=MultiRLModuleSpec(
                rl_module_specs={"shared": RLModuleSpec(module_class=policy_module())}
            )
        )
        .training(
            train_batch_size_per_learner=args.batch,
            minibatch_size=max(8, args.batch // 2),
            num_epochs=2,
            lr=3e-4,
        )
        .learners(num_learners=0)
    )


def fits(ray: Any, runners: int, cpus: float) -> bool:
    """Whether the cluster's nodes can hold ``runners`` env runners of ``cpus`` each (else
    RLlib would wait for them for ever); says why not."""
    room = sum(int(n["Resources"].get("CPU", 0) // cpus) for n in ray.nodes() if n["Alive"])
    if room >= runners:
        return True
    print(
        f"{runners} env runners of {cpus:g} CPUs (a world each) do not fit: the cluster's "
        f"nodes hold {room}. Use fewer --env-runners, more nodes, or a new local cluster "
        "with more --num-cpus (its worlds then share the cores).",
        file=sys.stderr,
    )
    return False


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--address", default=None, help="Ray cluster (default: a new local one)")
    p.add_argument("--config", default=str(REPO / "configs" / "policy_12x12.yaml"))
    p.add_argument("--env-runners", type=int, default=2, help="env runners, a world each")
    p.add_argument("--profile", default="training", help="profile of the worlds")
    p.add_argument(
        "--cpus-per-runner",
        type=float,
        default=None,
        help="CPUs an env runner reserves (default: its world's, 0.5 a process in training)",
    )
    p.add_argument("--iterations", type=int, default=2)
    p.add_argument("--batch", type=int, default=32, help="env steps per training iteration")
    p.add_argument("--episode-s", type=float, default=40.0, help="sim seconds an episode lasts")
    p.add_argument("--range-m", type=float, default=3.0, help="mapping range of the robots")
    p.add_argument("--seed", type=int, default=2)
    p.add_argument("--out", default="runs/rllib", help="checkpoints and the worlds' run folders")
    p.add_argument("--num-cpus", type=float, default=None, help="CPUs of a new local cluster")
    return p.parse_args(argv)


def main(args: argparse.Namespace) -> int:
    import ray
    from ray.rllib.utils.metrics import (
        ENV_RUNNER_RESULTS,
        NUM_ENV_STEPS_SAMPLED_LIFETIME,
        NUM_EPISODES_LIFETIME,
    )

    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    from usar_swarm.apps.ray_cluster import connect

    if args.address is None:  # a new local cluster
        connect(None, num_cpus=args.num_cpus, include_dashboard=False)
    else:
        connect(args.address)
    config = build(args)
    if not fits(ray, args.env_runners, config.num_cpus_per_env_runner):
        ray.shutdown()
        return 2
    algo = config.build_algo()
    steps = episodes = 0
    wall = 0.0
    history = []
    try:
        for i in range(1, args.iterations + 1):
            t0 = time.monotonic()
            result = algo.train()
            wall += time.monotonic() - t0
            runners = result.get(ENV_RUNNER_RESULTS, {})
            steps = int(runners.get(NUM_ENV_STEPS_SAMPLED_LIFETIME, steps))
            episodes = int(runners.get(NUM_EPISODES_LIFETIME, episodes))
            ret = runners.get("episode_return_mean")
            history.append({"iteration": i, "env_steps": steps, "episodes": episodes,
                            "wall_s": round(wall, 1), "episode_return_mean": ret})  # fmt: skip
            print(
                f"iteration {i}: env steps {steps}, episodes {episodes}, "
                f"return mean {ret if ret is None else round(float(ret), 2)}, wall {wall:.0f} s",
                flush=True,
            )
        checkpoint = out / "checkpoint"
        algo.save_to_path(str(checkpoint))
    finally:
        algo.stop()
        ray.shutdown()
    figures = {
        "env_runners": args.env_runners,
        "iterations": args.iterations,
        "env_steps": steps,
        "episodes": episodes,
        "wall_s": round(wall, 1),
        "env_steps_per_s": round(steps / wall, 3) if wall else None,
        "episodes_per_h": round(episodes / wall * 3600, 1) if wall else None,
        "checkpoint": str(checkpoint),
        "history": history,
    }
    (out / "train.json").write_text(json.dumps(figures, indent=1))
    print(
        f"env_steps_per_s={figures['env_steps_per_s']} episodes_per_h={figures['episodes_per_h']}"
        f" checkpoint={checkpoint}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(parse()))

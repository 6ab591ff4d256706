"""The ``minari`` command: a policy's episodes in a gridnav Gymnasium environment, written as a
Minari dataset (arrow backend) that ``minari.load_dataset`` reads and ``gridnav train --data
minari:NAME`` learns from (:mod:`gridnav.minari_data`)."""

from __future__ import annotations

import time
from pathlib import Path

from .args import Progress, UsageError, add_rays_flag, check_run_folder, int_in, load_policy, policy_rays, seed, walls

EPISODES_MAX = 10**8
"""Most episodes one export records (each is written as it ends; memory holds one)."""


def parser_minari(sub):
    from ..minari_data import ENV_IDS

    p = sub.add_parser("minari", help="record a policy's episodes in a gridnav env as a Minari dataset (offline RL)")
    p.add_argument("--env", required=True, help="Gymnasium ID: " + ", ".join(ENV_IDS))
    p.add_argument("--walls", type=walls, help="walls per world (the env's default: 0)")
    add_rays_flag(p, "the env observes (default: a model's own, else 8)")
    p.add_argument("--episodes", type=int_in(1, EPISODES_MAX, "episodes"), default=100, help="episodes (default 100)")
    p.add_argument("--policy", required=True, help="expert (in PhysicsNavContinuous-v0 the A* expert as velocity "
                   "commands), mapping, bug2, random, or a model, DAgger or RL folder")
    p.add_argument("--name", required=True, help="the dataset id, (namespace/)name-vN, e.g. gridnav/GridNav-expert-v0")
    p.add_argument("--out", type=Path, help="the datasets folder, the dataset going to OUT/NAME (default "
                   "$MINARI_DATASETS_PATH, else ~/.minari/datasets: Minari's own rule)")
    p.add_argument("--seed", type=seed, default=0, help="episode i resets with a seed drawn from it (default 0)")
    p.add_argument("--force", action="store_true", help="replace a dataset of that name (replaced whole at the end)")
    p.add_argument("--author", default="gridnav", help="the metadata's author (default gridnav)")
    p.add_argument("--description", help="the metadata's description (default: episodes, policy and env)")
    p.add_argument("--code-permalink", help="the metadata's code_permalink (a link to the code that made it)")


def _policy(args, kwargs: dict):
    """The policy ``--policy`` names, for ``--env``: the expert in the continuous env is
    physics.ExpertDrive on that env's settings."""
    from ..envs import CONTINUOUS_ENV_ID

    if args.env == CONTINUOUS_ENV_ID and args.policy in ("expert", "expert-drive"):
        from physics import ExpertDrive

        return ExpertDrive(env_kwargs=kwargs)
    return load_policy(args.policy, seed=args.seed)


def cmd_minari(args) -> int:
    import gymnasium as gym

    from ..minari_data import ENV_IDS, check_dataset_id, check_policy, dataset_path, datasets_root, export

    check_dataset_id(args.name, "--name")
    if args.env not in ENV_IDS:
        raise UsageError(f"--env: {args.env!r} is not a gridnav environment; expected one of {', '.join(ENV_IDS)}")
    kwargs = {"walls": args.walls} if args.walls is not None else {}
    policy = _policy(args, kwargs)
    rays = policy_rays(policy, args.rays)
    if rays != 8:
        kwargs["rays"] = rays
    env = gym.make(args.env, **kwargs)
    progress = Progress("minari", unit="episode")
    t0 = time.perf_counter()
    try:
        check_policy(env, policy)  # every flag checked before the output is
        folder = dataset_path(args.name, args.out)
        check_run_folder(folder, args.force, "--out" if args.out is not None else "--name", inputs=[args.policy])
        path, steps = export(args.name, env, policy, args.episodes, args.seed, root=args.out, replace=args.force,
                             progress=progress, author=args.author, description=args.description,
                             code_permalink=args.code_permalink)
    finally:
        progress.close()
        env.close()
    where = f" with MINARI_DATASETS_PATH={datasets_root(args.out)}" if args.out is not None else ""
    print(f"{args.episodes} episodes, {steps} steps of {policy.name} in {args.env} in {time.perf_counter() - t0:.2f} s "
          f"-> {path} (minari.load_dataset({args.name!r}){where})")
    return 0

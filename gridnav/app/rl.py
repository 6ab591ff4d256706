"""The ``rl`` command: train a stable-baselines3 agent on a gridnav Gymnasium environment and
save the policy (safetensors + JSON, never SB3's zip) with its learning curve (JSON, CSV, PNG).

Everything is written into a temporary folder beside ``--out`` and renamed into place at the
end, so a failure or Ctrl-C leaves nothing half-written.
"""

from __future__ import annotations

import sys
from pathlib import Path

from .args import (
    Progress, UsageError, add_ray_flag, add_rays_flag, check_out_folder, executor_from_args, int_in, model_seed, walls,
)

CURVE_FILES = ("curve.json", "curve.csv", "curve.png")


def parser_rl(sub):
    from ..envs import CONTINUOUS_ENV_ID, GRID_ENV_ID

    p = sub.add_parser("rl", help="train PPO / DQN / recurrent PPO (SAC: continuous env) on a gridnav env, save "
                                  "policy + curve")
    p.add_argument("--algo", default="ppo", help="ppo (default), dqn (Discrete moves), recurrent-ppo (sb3-contrib's "
                                                 "RecurrentPPO, an LSTM policy; Discrete moves) or sac (a Box action env)")
    p.add_argument("--mask", action="store_true",
                   help="invalid-action masking: a move the rays show blocked is never taken (gridnav.legality's rule); "
                        "ppo trains as sb3-contrib's MaskablePPO, recurrent-ppo masks only when the saved policy acts")
    p.add_argument("--env", help=f"Gymnasium ID (default {GRID_ENV_ID}; with --algo sac {CONTINUOUS_ENV_ID}); "
                                 "also gridnav/PhysicsNav-v0")
    p.add_argument("--steps", type=int_in(1, 10**9, "steps"), help="training env steps, rounded up to the algorithm's whole rollouts (default: the "
                   "algorithm's, or the env's in gridnav.rl.config.BUDGETS)")
    p.add_argument("--seed", type=model_seed, default=0, help="network, algorithm and training-env seed (default 0)")
    p.add_argument("--walls", type=walls, default=0, help="walls per world (default 0)")
    p.add_argument("--out", required=True, type=Path, help="folder for policy.json + policy.safetensors + curve.*")
    add_rays_flag(p, "the policy observes (default 8; `evaluate` then drives it with as many)")
    add_ray_flag(p)


def check_policy_out(path: Path) -> None:
    """Refuse an --out that is a file, a symlink (the folder is replaced whole), or a non-empty
    folder that holds no gridnav RL policy."""
    check_out_folder(path, replaced=True)
    if path.is_dir() and any(path.iterdir()) and not (path / "policy.json").is_file():
        raise UsageError(f"--out: {str(path)!r} is not empty and holds no gridnav RL policy; refusing to overwrite it")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise UsageError(f"--out: {str(parent)!r} is a file, so {str(path)!r} cannot be created")
            break


def cmd_rl(args) -> int:
    import json

    from ..envs import CONTINUOUS_ENV_ID, GRID_ENV_ID
    from ..rl.config import RLConfig, check_algo_env, default_config

    if args.env is None:
        args.env = CONTINUOUS_ENV_ID if args.algo == "sac" else GRID_ENV_ID
    check_algo_env(args.algo, args.env)  # unknown algo / env, or a mismatch: one line, before any work
    check_policy_out(args.out)
    base = default_config(args.algo, env_id=args.env)
    env = {**base.env, "walls": args.walls, **({} if args.rays is None else {"rays": args.rays})}
    steps = base.steps if args.steps is None else args.steps
    config = RLConfig(**{**base.to_dict(), "hidden": base.hidden, "env": env, "env_id": args.env, "steps": steps,
                         "seed": args.seed, "mask": args.mask})
    from ..files import atomic_folder
    from ..rl.train import train, train_elsewhere

    print(f"training {config.algo}{' (masked)' if config.mask else ''} on {config.env_id} ({env}) for {config.steps:,} steps, seed {config.seed}, "
          f"{config.n_envs} envs", file=sys.stderr)
    with executor_from_args(args) as executor:
        if executor is None:
            bar = Progress(f"rl {config.algo}", "step")
            try:
                result = train(config, progress=lambda done, total, stats: bar(done, total))
            finally:
                bar.close()
        else:  # one Ray task trains it: the same seeded run, shipped back as the greedy net and curve
            print("training as a Ray task (no progress bar until it returns)", file=sys.stderr)
            jobs = executor.imap(train_elsewhere, [config])
            try:
                result = next(jobs)
            finally:
                jobs.close()
    with atomic_folder(args.out) as tmp:
        result.save(tmp)
        write_curve(result.curve, tmp)
    w = result.curve.windowed()
    last = f"{w['success'][-1]:.3f}" if len(w["success"]) else "n/a"
    print(json.dumps({"algo": config.algo, "masked": config.mask, "env": config.env_id, "steps": result.steps_done,
                      "steps_asked": config.steps, "seed": config.seed,
                      "episodes": int(len(result.curve.returns)), "train_success_last100": last,
                      "wall_s": round(result.wall_time, 1), "out": str(args.out)}))
    return 0


def write_curve(curve, folder: Path) -> None:
    """``curve.json`` (every episode), ``curve.csv`` (the same with 100-episode running means)
    and ``curve.png`` (running success and return against training steps) into ``folder``."""
    import json

    from ..files import write_text_atomic
    from ..plots import new_figure, save_png

    w = curve.windowed()
    write_text_atomic(folder / "curve.json", json.dumps({**curve.to_dict(), "window": 100,
                                                          "success_100": w["success"].tolist(),
                                                          "return_100": w["return"].tolist()}) + "\n")
    rows = ["timesteps,return,length,success,success_100,return_100"]
    rows += [f"{t},{r:.6g},{n},{int(s)},{a:.6g},{b:.6g}" for t, r, n, s, a, b in
             zip(curve.timesteps, curve.returns, curve.lengths, curve.success, w["success"], w["return"])]
    write_text_atomic(folder / "curve.csv", "\n".join(rows) + "\n")
    fig = new_figure(6, 4, dpi=110)
    ax = fig.subplots()
    ax.plot(w["timesteps"], w["success"], color="C0", label="success (last 100 episodes)")
    ax.set_xlabel("training env steps")
    ax.set_ylabel("success rate")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(w["timesteps"], w["return"], color="C1", alpha=0.7, label="return (last 100 episodes)")
    ax2.set_ylabel("episode return")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, loc="lower right")
    fig.tight_layout()
    save_png(fig, folder / "curve.png")

"""``gridnav demo``: every capability once, small enough for a few minutes (the README's "The
demo"): expert data under both diagonal rules, models, closed loop on the grid and in the dynamic
pymunk world (a body with mass pushed by bounded forces, contacts solved by pymunk), the
fidelity report with the expert's dynamics, a Rerun recording and a video showing the continuous
trajectory and the contact points, and ``results.md``."""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

from .args import check_run_folder, dataset_config_from_args, int_in, model_seed, register_backends, runs, worlds
from .reports import demo_results, describe_dataset, results_tables


def parser_demo(sub):
    p = sub.add_parser("demo", help="the main job: data, models, closed loop on grid and physics, fidelity, .rrd, mp4")
    p.add_argument("--preset", default="paper-3k", help="training data (default paper-3k)")
    p.add_argument("--runs", type=runs, help="use only this many of the preset's runs")
    p.add_argument("--models", default="rf,mlp", help="comma-separated models to train (default rf,mlp)")
    p.add_argument("--worlds", type=worlds, default=300, help="evaluation worlds per backend")
    p.add_argument("--episodes", type=int_in(1, 1000), default=3, help="episodes in the recording and the video")
    p.add_argument("--seed", type=model_seed, default=0)
    p.add_argument("--out", type=Path, default=Path("runs/demo"),
                   help="run folder (default runs/demo); it must be new or empty")
    p.add_argument("--force", action="store_true", help="replace an --out folder that holds files (replaced whole "
                   "when the demo has finished)")


def cmd_demo(args) -> int:
    """The demo's stages in order; each prints one line stamped with the seconds since the start.

    The demo owns ``--out``: it is written into a hidden staging folder beside it that replaces
    it whole at the end (:func:`gridnav.files.atomic_folder`), so an interrupted or failed demo
    leaves nothing there; paths are printed as they will be once it is in place."""
    from ..files import atomic_folder
    from ..models import check_model_name

    register_backends()
    check_run_folder(args.out, args.force)
    names = [check_model_name(m.strip()) for m in args.models.split(",") if m.strip()]
    t_start = time.perf_counter()
    base = dataset_config_from_args(args)
    files = []

    def stage(text):
        print(f"[{time.perf_counter() - t_start:6.1f} s] {text}", flush=True)

    with atomic_folder(args.out) as out:
        shown = lambda path: args.out / Path(path).relative_to(out)  # noqa: E731 - the path once committed
        data = _datasets(base, args.preset, out, files, stage, shown)
        results, policies = _closed_loop(base, data, names, args.worlds, args.seed, out, files, stage)
        _fidelity(base, args.seed, out, files, stage)
        _recording(base, policies, names, args.episodes, args.seed, out, files, stage)
        _results(results, out, files)
        files = [shown(f) for f in files]
    print("\nfiles:")
    for f in files:
        print(f"  {f}")
    print(f"open the recording with: rerun {args.out / 'demo.rrd'}")
    stage("done")
    return 0


def _datasets(base, preset: str, out: Path, files: list, stage, shown) -> dict:
    """1. data: the paper's rule for the grid, no-corner-cut labels for the physics world."""
    from ..dataset import load_dataset, rebuild_world, write_dataset
    from ..expert import astar

    data = {}
    for rule in ("free", "no-corner-cut"):
        config = replace(base, world=replace(base.world, diagonal=rule))
        path, rows = write_dataset(config, out / f"{preset}-{rule}.parquet")
        data[rule] = load_dataset(path)
        files.append(path)
        stage(f"dataset {rule}: {config.runs} runs, {rows} rows -> {shown(path)}")
    print(describe_dataset(data["free"]))
    world = rebuild_world(base, 0)
    print("run 0 with the expert's path (S start, G goal, * path, # blocked; north up):")
    print(world.render(astar(world.occupancy, world.start, world.goal)))
    return data


def _closed_loop(base, data: dict, names: list, worlds: int, seed: int, out: Path, files: list, stage):
    """2. models, 3. closed loop: grid models on the grid, no-corner-cut models in physics.
    Returns the summaries by label and the policies by (model, backend)."""
    from ..dagger import fit
    from ..evaluate import EvalConfig, ExpertPolicy, ModelPolicy, evaluate
    from ..models import make_model, save_model

    results, policies = {}, {}
    for rule, backend in (("free", "grid"), ("no-corner-cut", "physics")):
        ev = EvalConfig(backend=backend, diagonal=rule, trace=False)  # summaries only
        wc = replace(base.world, diagonal=ev.expert_rule)
        summary, _ = evaluate(ExpertPolicy(), wc, worlds, seed, ev)
        results[f"expert ({backend})"] = summary
        for name in names:
            t0 = time.perf_counter()
            model = fit(lambda: make_model(name, random_state=seed), "dist+dir", data[rule])
            fit_s = time.perf_counter() - t0
            mdir = save_model(model, out / "models" / f"{name}-{rule}", "dist+dir",
                              train_config={"dataset": replace(base, world=wc).to_dict()})
            files.append(mdir)
            policies[(name, backend)] = ModelPolicy(model, "dist+dir", name)
            summary, _ = evaluate(policies[(name, backend)], wc, worlds, seed, ev)
            results[f"{name} ({backend})"] = summary
            stage(f"{name} on {rule} labels: fitted in {fit_s:.1f} s; {backend}: success "
                  f"{summary['success_rate']:.3f}, SPL {summary['spl']:.3f}")
    return results, policies


def _fidelity(base, seed: int, out: Path, files: list, stage) -> None:
    """4. grid vs physics sensors and moves, and the dynamic body's figures for the expert."""
    from ..experiments import fidelity

    fcfg = fidelity.FidelityConfig(seed=seed)
    fsum, fpaths = fidelity.fidelity_report(replace(base, runs=min(base.runs, 500)), out / "fidelity", fcfg,
                                           out / "fidelity" / "summary.json")
    files.append(out / "fidelity" / "report.md")
    stage(f"fidelity: axis agreement {fsum['axis_agreement']:.4f}, diagonal {fsum['diagonal_agreement']:.4f}, "
          f"expert completion in physics free {fsum['expert_completion']['free']:.4f} / "
          f"no-corner-cut {fsum['expert_completion']['no-corner-cut']:.4f}")
    d = fsum["dynamics"]["no-corner-cut"]
    stage(f"dynamics (no-corner-cut expert): SPL {d['spl']:.4f}, {d['time_per_move_axis']:.2f} s per axis move, "
          f"{d['time_per_move_diagonal']:.2f} s per diagonal move, overshoot <= {d['overshoot_max']:.3f} cells; "
          f"free expert: {fsum['dynamics']['free']['contacts_per_episode']:.2f} contacts per episode")


def _recording(base, policies: dict, names: list, episodes: int, seed: int, out: Path, files: list, stage) -> None:
    """5. a recording and a video of the first model driving in physics (continuous trail, contacts)."""
    from viz.record import RecordConfig, record_episodes
    from viz.scene import build_tracks
    from viz.video import VideoConfig, write_video

    from ..evaluate import EvalConfig, ExpertPolicy, eval_worlds, run_episodes

    ev = EvalConfig(backend="physics", diagonal="no-corner-cut")
    worlds = eval_worlds(replace(base.world, diagonal="no-corner-cut"), episodes, seed + 1)
    policy = policies[(names[0], "physics")] if names else ExpertPolicy()
    tracks = build_tracks(run_episodes(policy, worlds, ev), ev)
    files += record_episodes(tracks, out / "demo.rrd", RecordConfig())
    info = write_video(tracks, out / "demo.mp4", VideoConfig(view="both", width=960, height=480))
    files.append(info.path)
    contacts = sum(len(t.contacts) for t in tracks)
    stage(f"recording and video of {len(tracks)} {policy.name} episodes in physics "
          f"({sum(len(t.trail) for t in tracks)} trail points, {contacts} contacts)")


def _results(results: dict, out: Path, files: list) -> None:
    """The tables on the terminal and in results.md."""
    from ..files import write_text_atomic

    print("\n" + results_tables(results))
    write_text_atomic(out / "results.md", demo_results(results))
    files.append(out / "results.md")

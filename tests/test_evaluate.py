"""Closed-loop evaluation: policies, lockstep stepping, episode endings and metrics."""

import math

import numpy as np
import pytest

from gridnav import ConfigError, GridWorld, WorldConfig
from gridnav.evaluate import (
    EvalConfig, Episode, ExpertPolicy, ModelPolicy, Policy, RandomPolicy, deviation_bucket, eval_worlds,
    evaluate, path_deviation, run_episodes, summarize,
)
from gridnav_reference import cost_to_go, reference_episode, reference_expert_move


class NearestObstacle(Policy):
    """Always steps toward the closest reading (ties: lower index): it must crash."""

    name = "nearest-obstacle"

    def act(self, obs, episodes):
        return np.argmin(np.column_stack([obs[f"sensor_{i}"] for i in range(8)]), axis=1)


@pytest.mark.parametrize("rule", ["free", "no-corner-cut"])
def test_expert_is_perfect_on_the_grid(rule):
    summary, episodes = evaluate(ExpertPolicy(), WorldConfig(wall_count=3, diagonal=rule), worlds=150,
                                 seed=4, config=EvalConfig(diagonal=rule))
    assert summary["success_rate"] == 1.0 and summary["spl"] == 1.0 and summary["soft_spl"] == 1.0
    assert summary["collision_rate"] == 0.0 and summary["loop_rate"] == 0.0
    for e in episodes:
        assert e.steps == e.optimal_moves
        assert all(m >> a & 1 for a, m in zip(e.actions, e.optimal))


def test_walking_into_the_nearest_obstacle_always_collides():
    summary, episodes = evaluate(NearestObstacle(), WorldConfig(), worlds=200, seed=1)
    assert summary["success_rate"] == 0.0
    assert summary["collision_rate"] == 1.0
    assert all(e.statuses[-1] == "collision" and e.cells[-1] == e.cells[-2] for e in episodes)


def test_collision_stay_mode_goes_on_until_the_cap():
    worlds = eval_worlds(WorldConfig(), 20, seed=2)
    eps = run_episodes(NearestObstacle(), worlds, EvalConfig(on_collision="stay", loop_window=0))
    for e in eps:
        assert e.outcome == "timeout"
        assert e.steps == math.ceil(3.0 * e.optimal_moves)
        assert e.statuses.count("collision") >= 1


CORRIDOR = """
    ..........
    S........G
    ..........
"""


class EastWest(Policy):
    """East on an even column, west on an odd one: a function of the observation alone."""

    name = "east-west"
    memoryless = True

    def act(self, obs, episodes):
        return np.where(np.asarray(obs["cell_x"]) % 2 == 0, 2, 6)


def test_loop_detection_ends_a_memoryless_back_and_forth():
    world = GridWorld.from_ascii(CORRIDOR)
    (ep,) = run_episodes(EastWest(), [world], EvalConfig(loop_window=5))
    assert ep.outcome == "loop" and ep.steps == 2 and ep.cells == [(0, 1), (1, 1), (0, 1)]
    assert ep.loop_window == 5
    (ep,) = run_episodes(EastWest(), [world], EvalConfig(loop_window=0))
    assert ep.outcome == "timeout" and ep.steps == 27 and ep.loop_window == 0


def test_the_loop_rule_skips_a_policy_with_memory():
    class Counting(EastWest):  # the same moves, from a step counter: state, not the observation
        memoryless = False

        def reset(self, worlds, diagonal, first_index=0):
            self.t = 0

        def act(self, obs, episodes):
            self.t += 1
            return np.full(len(episodes), 2 if self.t % 2 else 6)

    class Undeclared(Policy):  # declares nothing: the base's default, not memoryless (the safe one)
        name = "undeclared"
        reset, act = Counting.reset, Counting.act

    world = GridWorld.from_ascii(CORRIDOR)
    for policy in (Counting(), Undeclared()):
        (ep,) = run_episodes(policy, [world], EvalConfig(loop_window=5))
        assert ep.cells[:3] == [(0, 1), (1, 1), (0, 1)]
        assert ep.outcome == "timeout" and ep.steps == 27 and ep.loop_window == 0
    s = summarize(run_episodes(Counting(), [world] * 3, EvalConfig()))
    assert s["loop_window"] == 0 and s["loop_rate"] == 0.0 and s["timeout_rate"] == 1.0
    s = summarize(run_episodes(EastWest(), [world] * 3, EvalConfig()))
    assert s["loop_window"] == 5 and s["loop_rate"] == 1.0


def test_which_policies_are_memoryless():
    from gridnav.dagger import Mixture
    from gridnav.evaluate import is_memoryless
    from gridnav.mapfeatures import MapFeaturePolicy
    from gridnav.models.gru import GRUPolicy
    from gridnav.policies import Bug2Policy, MappingPolicy
    from gridnav.rl.policy import RLPolicy

    from sklearn.dummy import DummyClassifier

    assert is_memoryless(ExpertPolicy()) and is_memoryless(ModelPolicy(DummyClassifier(), "dist+dir", "m"))
    assert RLPolicy.memoryless is True
    for cls in (RandomPolicy, Bug2Policy, MappingPolicy, GRUPolicy, MapFeaturePolicy, Mixture):
        assert cls.memoryless is False, cls
    assert not is_memoryless(object())


def test_lockstep_equals_one_at_a_time():
    worlds = eval_worlds(WorldConfig(wall_count=2), 40, seed=9)
    for make in (lambda: RandomPolicy(5), ExpertPolicy):
        a = run_episodes(make(), worlds, lockstep=True)
        b = run_episodes(make(), worlds, lockstep=False)
        for x, y in zip(a, b):
            assert (x.actions, x.cells, x.statuses, x.outcome) == (y.actions, y.cells, y.statuses, y.outcome)


def test_lockstep_equals_one_at_a_time_for_a_fitted_model():
    from sklearn.ensemble import RandomForestClassifier

    from gridnav import DatasetConfig, generate_dataset
    from gridnav.features import feature_matrix

    df = generate_dataset(DatasetConfig(runs=300, seed=3))
    rf = RandomForestClassifier(n_estimators=20, random_state=0).fit(feature_matrix(df, "dist+dir"), df["action"])
    worlds = eval_worlds(WorldConfig(), 30, seed=11)
    a = run_episodes(ModelPolicy(rf, "dist+dir", "rf"), worlds, lockstep=True)
    b = run_episodes(ModelPolicy(rf, "dist+dir", "rf"), worlds, lockstep=False)
    assert [(e.actions, e.outcome) for e in a] == [(e.actions, e.outcome) for e in b]
    assert sum(e.success for e in a) > 0  # a real learned policy reaches some goals


def _episode(cost, moves, outcome, path_length, final, statuses=("arrived",), dev=0.0):
    world = GridWorld(np.zeros((3, 3), bool), (0, 0), (2, 2))
    ep = Episode(world, cost, moves, dev)
    ep.actions = [1] * len(statuses)
    ep.statuses = list(statuses)
    ep.outcome, ep.path_length, ep.final_cost_to_go = outcome, path_length, final
    return ep


def test_metrics_on_hand_built_episodes():
    eps = [
        _episode(10.0, 8, "success", 10.0, 0.0, ["arrived"] * 8),                 # perfect
        _episode(10.0, 8, "success", 12.5, 0.0, ["arrived"] * 10, dev=2.5),       # detour
        _episode(8.0, 6, "collision", 3.0, 6.0, ["arrived"] * 3 + ["collision"], dev=5.0),
        _episode(4.0, 4, "loop", 2.0, 4.0, ["arrived"] * 2),
    ]
    s = summarize(eps, n_boot=200)
    assert s["episodes"] == 4
    assert s["success_rate"] == pytest.approx(0.5)
    assert s["spl"] == pytest.approx((1.0 + 10.0 / 12.5 + 0 + 0) / 4)
    # soft-SPL: progress (1 - d_T / d_0) times efficiency l / max(l, p)
    assert s["soft_spl"] == pytest.approx((1.0 + 0.8 + (1 - 6 / 8) * 1.0 + 0.0) / 4)
    assert s["collision_rate"] == pytest.approx(0.25)
    assert s["loop_rate"] == pytest.approx(0.25)
    assert s["timeout_rate"] == 0.0
    assert s["mean_steps"] == pytest.approx((8 + 10 + 4 + 2) / 4)
    lo, hi = s["success_rate_ci"]
    assert 0.0 <= lo <= 0.5 <= hi <= 1.0
    assert s["by_deviation"]["0-1"] == {"episodes": 2, "success_rate": 0.5, "spl": 0.5}
    assert s["by_deviation"]["2-3"] == {"episodes": 1, "success_rate": 1.0, "spl": pytest.approx(0.8)}
    assert s["by_deviation"]["4+"]["episodes"] == 1 and s["by_deviation"]["4+"]["success_rate"] == 0.0


def test_path_deviation_and_buckets():
    assert path_deviation([(0, 0), (1, 1), (2, 2)], (0, 0), (2, 2)) == 0.0
    assert path_deviation([(0, 0), (0, 3), (4, 0)], (0, 0), (4, 0)) == 3.0
    assert [deviation_bucket(d) for d in (0, 1.9, 2, 3.99, 4, 9)] == ["0-1", "0-1", "2-3", "2-3", "4+", "4+"]


def _same_as_reference(episodes, worlds, policy_of, **kw):
    outcomes = []
    for i, (e, w) in enumerate(zip(episodes, worlds)):
        ref = reference_episode(w.occupancy, w.start, w.goal, policy_of(w), **kw)
        got = {"actions": e.actions, "cells": e.cells, "outcome": e.outcome, "path_length": e.path_length,
               "final_cost_to_go": e.final_cost_to_go}
        assert got == ref, f"episode {i}"
        outcomes.append(e.outcome)
    return outcomes


@pytest.mark.parametrize("rule", ["free", "no-corner-cut"])
def test_expert_episodes_match_the_plain_reference_loop(rule):
    worlds = eval_worlds(WorldConfig(wall_count=3, obstacle_prob=0.2, diagonal=rule), 100, seed=21)
    eps = run_episodes(ExpertPolicy(), worlds, EvalConfig(diagonal=rule))

    def expert_of(w):
        dist = cost_to_go(w.occupancy, w.goal, rule)
        return lambda obs: reference_expert_move(w.occupancy, dist, obs["cell"], w.goal, rule)

    assert set(_same_as_reference(eps, worlds, expert_of, rule=rule)) == {"success"}


@pytest.mark.parametrize("on_collision", ["end", "stay"])
def test_model_episodes_match_the_plain_reference_loop(on_collision):
    from sklearn.ensemble import RandomForestClassifier

    from gridnav import DatasetConfig, generate_dataset
    from gridnav.features import feature_matrix

    df = generate_dataset(DatasetConfig(runs=40, seed=8))
    rf = RandomForestClassifier(n_estimators=8, max_depth=6, random_state=0, n_jobs=1)
    rf.fit(feature_matrix(df, "dist+dir"), df["action"])
    worlds = eval_worlds(WorldConfig(wall_count=1), 100, seed=22)
    eps = run_episodes(ModelPolicy(rf, "dist+dir", "rf"), worlds, EvalConfig(on_collision=on_collision))

    def model_of(w):
        return lambda obs: rf.predict(np.array([[*obs["sensors"], obs["distance_to_goal"], obs["goal_direction"]]],
                                               dtype=float))[0]

    outcomes = _same_as_reference(eps, worlds, model_of, on_collision=on_collision)
    assert "success" in outcomes and len(set(outcomes)) >= 3, sorted(set(outcomes))  # not a trivial match


def test_evaluation_worlds_are_not_training_worlds():
    from gridnav import DatasetConfig, rebuild_world

    train = {rebuild_world(DatasetConfig(runs=200, seed=0), r).occupancy.tobytes() for r in range(200)}
    test = {w.occupancy.tobytes() for w in eval_worlds(WorldConfig(), 200, seed=0)}
    assert not train & test


def test_bad_evaluation_config():
    with pytest.raises(ConfigError, match="backend"):
        EvalConfig(backend="mujoco")
    with pytest.raises(ConfigError, match="on_collision"):
        EvalConfig(on_collision="bounce")
    with pytest.raises(ConfigError, match="worlds"):
        evaluate(ExpertPolicy(), worlds=0)


def test_cli_evaluate_json(tmp_path, capsys):
    import json

    from gridnav.app.cli import main

    out = tmp_path / "r" / "eval.json"
    assert main(["evaluate", "--policy", "expert", "--worlds", "30", "--json", str(out), "--out",
                 str(tmp_path / "r" / "eval.md")]) == 0
    rec = json.loads(out.read_text())
    for key in ("success_rate", "spl", "soft_spl", "collision_rate", "loop_rate", "timeout_rate", "mean_steps", "episodes"):
        assert key in rec
    assert rec["success_rate"] == 1.0 and rec["episodes"] == 30
    assert rec["loop_window"] == 5  # the expert is memoryless: the paper's rule applied
    text = capsys.readouterr().out
    assert "| expert (grid) | 30 |" in text and "last 5 cells" in text
    for policy, flag, window in (("expert", ["--loop-window", "0"], 0), ("expert", ["--loop-window", "9"], 9),
                                 ("bug2", ["--loop-window", "9"], 0)):
        assert main(["evaluate", "--policy", policy, "--worlds", "5", "--walls", "3", "--json", str(out), *flag]) == 0
        assert json.loads(out.read_text())["loop_window"] == window, (policy, flag)
    assert "Loop rule: off" in capsys.readouterr().out


@pytest.mark.parametrize("argv, needle", [
    (["--policy", "expert", "--worlds", "0"], "--worlds"),
    (["--policy", "expert", "--backend", "gazebo"], "backend"),
    (["--policy", "/nonexistent/model"], "--policy"),
    (["--policy", "expert", "--loop-window", "-1"], "--loop-window"),
    (["--policy", "expert", "--loop-window", "five"], "--loop-window"),
])
def test_cli_evaluate_bad_input(argv, needle, capsys):
    from gridnav.app.cli import main

    assert main(["evaluate", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]


def test_expert_is_perfect_in_physics():
    summary, episodes = evaluate(ExpertPolicy(), WorldConfig(wall_count=2, diagonal="no-corner-cut"), worlds=40,
                                 seed=6, config=EvalConfig(backend="physics"))
    assert summary["success_rate"] == 1.0 and summary["spl"] == 1.0 and summary["collision_rate"] == 0.0
    assert all(set(e.statuses) == {"arrived"} and len(e.trajectory[0]) > 0 for e in episodes)


def test_noisy_physics_sensors_are_reproducible():
    import physics

    config = EvalConfig(backend="physics", options=physics.PhysicsConfig(sensor_noise_std=0.2))
    worlds = eval_worlds(WorldConfig(diagonal="no-corner-cut"), 5, seed=2)
    a, b = (run_episodes(ExpertPolicy(), worlds, config) for _ in range(2))
    assert all(np.array_equal(np.array(x.sensors), np.array(y.sensors)) for x, y in zip(a, b))
    assert any(not np.allclose(np.array(x.sensors), np.rint(np.array(x.sensors))) for x in a)


def test_summarize_without_bootstrap_gives_nan_intervals_and_refuses_bad_counts():
    eps = run_episodes(ExpertPolicy(), eval_worlds(WorldConfig(), 4, 0))
    s = summarize(eps, n_boot=0)
    assert s["success_rate"] == 1.0 and all(math.isnan(v) for v in s["success_rate_ci"])
    assert summarize(eps, n_boot=50)["success_rate_ci"] == [1.0, 1.0]
    for bad in (-1, 10**7, 2.5, "10"):
        with pytest.raises(ConfigError, match="n_boot"):
            summarize(eps, n_boot=bad)

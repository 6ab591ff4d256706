"""The physics backend's batch (physics.evalbatch): an evaluation's lockstep group stepped
together by the vector envs' engine gives the episodes one PhysicsWorld per world gives, float
for float, when the sub-step trace is off."""

from dataclasses import replace

import numpy as np
import pytest

import physics  # noqa: F401  (registers the backend)
from gridnav.backend import Singles, backend_spec
from gridnav.evaluate import EvalConfig, ExpertPolicy, RandomPolicy, eval_worlds, evaluate, run_episodes
from gridnav.maps import draw_world, GridMap
from gridnav.world import WorldConfig
from physics import PhysicsBatch, PhysicsConfig

NOISY = PhysicsConfig(sensor_noise_std=0.05, speed_noise_std=0.1, heading_noise_std=0.1)


def _same(a, b):
    for x, y in zip(a, b, strict=True):
        assert x.cells == y.cells and x.positions == y.positions and x.actions == y.actions
        assert x.statuses == y.statuses and x.sim_time == y.sim_time and x.outcome == y.outcome
        assert np.array_equal(np.array(x.sensors), np.array(y.sensors))
        assert x.path_length == y.path_length and x.final_cost_to_go == y.final_cost_to_go


@pytest.mark.parametrize("walls, options, policy, on_collision", [
    (0, None, ExpertPolicy(), "end"),
    (3, None, RandomPolicy(3), "stay"),
    (3, NOISY, RandomPolicy(1), "stay"),
    (3, NOISY, RandomPolicy(2), "end"),
], ids=["expert", "random-walls", "random-noise-stay", "random-noise-end"])
def test_the_batch_drives_the_episodes_of_one_backend_per_world(walls, options, policy, on_collision):
    worlds = eval_worlds(WorldConfig(wall_count=walls, diagonal="no-corner-cut"), 40, 4)
    config = EvalConfig(backend="physics", options=options, on_collision=on_collision)
    one_each = run_episodes(policy, worlds, config, seed=4)
    together = run_episodes(policy, worlds, replace(config, trace=False), seed=4)
    _same(one_each, together)
    if walls:
        assert sum("collision" in e.statuses for e in together) > 0
    assert all(len(t) > 1 for e in one_each for t in e.trajectory)  # the trace: sub-step centres
    assert all(len(t) == 0 for e in together for t in e.trajectory)  # the batch keeps none


def test_evaluate_without_episodes_runs_the_batch_with_the_same_summary():
    wc = WorldConfig(wall_count=2, diagonal="no-corner-cut")
    kept, eps = evaluate(ExpertPolicy(), wc, worlds=30, seed=2, config=EvalConfig(backend="physics"))
    lean, none = evaluate(ExpertPolicy(), wc, worlds=30, seed=2, config=EvalConfig(backend="physics"),
                          keep_episodes=False)
    assert kept == lean and none == [] and len(eps) == 30


def test_worlds_the_engine_cannot_hold_together_fall_back_to_one_backend_each():
    occ = np.zeros((6, 11), dtype=bool)
    occ[2, 3:8] = True
    gmap = GridMap(occ, "ascii", None)
    worlds = [draw_world(gmap, np.random.default_rng(i), "no-corner-cut", 3.0) for i in range(4)]
    config = EvalConfig(backend="physics", trace=False)
    assert isinstance(backend_spec("physics").batch(worlds, config, 0, range(4)), Singles)
    assert isinstance(PhysicsBatch.make(eval_worlds(WorldConfig(), 2, 0), config, 0, range(2)), PhysicsBatch)
    _same(run_episodes(ExpertPolicy(), worlds, replace(config, trace=True)), run_episodes(ExpertPolicy(), worlds, config))

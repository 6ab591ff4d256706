"""The closed loop of velocity-command policies (physics.continuous): gridnav.evaluate drives a
continuous policy through the physics backend's own loop, with the metrics of every other."""

import json

import numpy as np
import pytest

from gridnav.errors import ConfigError
from gridnav.evaluate import EvalConfig, eval_rng, evaluate, run_episodes
from gridnav.world import WorldConfig, generate_world
from physics import ExpertDrive, PhysicsConfig
from physics.envconfig import PhysicsNavConfig

from test_cli import run_main

WC = WorldConfig(diagonal="no-corner-cut")
RADIUS = PhysicsNavConfig.from_kwargs({}, True).goal_radius


def test_the_expert_driven_by_velocity_commands_arrives_along_the_optimum():
    s, eps = evaluate(ExpertDrive(), WC, worlds=40, seed=0, config=EvalConfig(backend="physics"))
    assert s["success_rate"] == 1.0 and s["collision_rate"] == 0.0 and s["spl"] >= 0.95
    for e in eps:  # the driven path: from the start centre to within goal_radius of the goal's
        assert e.outcome == "success" and e.positions[0] == (e.world.start[0] + 0.5, e.world.start[1] + 0.5)
        gx, gy = e.world.goal
        assert np.hypot(e.positions[-1][0] - gx - 0.5, e.positions[-1][1] - gy - 0.5) <= RADIUS
        assert len(e.actions) == len(e.statuses) == len(e.positions) - 1 == e.steps
        assert all(np.hypot(*a) <= 1.0 + 1e-9 for a in e.actions)
        straight = np.hypot(gx - e.world.start[0], gy - e.world.start[1])
        assert straight - RADIUS <= e.path_length <= e.optimal_cost + 0.1  # driven, along the optimum


def test_commands_at_top_speed_into_a_turn_collide_so_the_metrics_see_contacts():
    """The same loop counts collisions: the expert without its braking (heading for each turn at
    top speed) runs into the walls ahead of its turns; with on_collision "stay" it drives on."""

    class Reckless(ExpertDrive):
        def command(self, obs, episodes, positions):
            c = super().command(obs, episodes, positions)
            n = np.hypot(c[:, 0], c[:, 1])[:, None]
            return np.where(n > 0, c / np.maximum(n, 1e-12), 0.0)

    walls = WorldConfig(wall_count=3, diagonal="no-corner-cut")
    careful, _ = evaluate(ExpertDrive(), walls, worlds=60, seed=0, config=EvalConfig(backend="physics"))
    s, eps = evaluate(Reckless(), walls, worlds=60, seed=0, config=EvalConfig(backend="physics"))
    assert careful["collision_rate"] == 0.0 and s["collision_rate"] >= 0.05
    hit = [e for e in eps if e.outcome == "collision"]
    assert hit and all(e.statuses[-1] == "collision" and "collision" not in e.statuses[:-1] for e in hit)
    s2, eps2 = evaluate(Reckless(), walls, worlds=60, seed=0, config=EvalConfig(backend="physics", on_collision="stay"))
    assert s2["collision_rate"] >= s["collision_rate"]  # contacts counted, but no longer the end
    assert all(e.outcome != "collision" for e in eps2)
    assert any(e.statuses.index("collision") < e.steps - 1 for e in eps2 if "collision" in e.statuses)


def test_episodes_do_not_depend_on_how_the_worlds_are_chunked():
    """World i drives with the noise streams (seed, first_index + i), however many run together."""
    config = EvalConfig(backend="physics", options=PhysicsConfig(speed_noise_std=0.2, heading_noise_std=0.2))
    worlds = [generate_world(WC, eval_rng(5, i)) for i in range(4)]
    whole = run_episodes(ExpertDrive(), worlds, config, seed=5)
    parts = run_episodes(ExpertDrive(), worlds[:1], config, seed=5) + run_episodes(
        ExpertDrive(), worlds[1:], config, seed=5, first_index=1)
    assert [e.positions for e in whole] == [e.positions for e in parts]
    other = run_episodes(ExpertDrive(), worlds, config, seed=6)
    assert [e.positions for e in other] != [e.positions for e in whole]  # the noise is the seed's


def test_a_backend_of_the_8_moves_refuses_a_continuous_policy():
    with pytest.raises(ConfigError, match="velocity commands"):
        evaluate(ExpertDrive(), WC, worlds=2, config=EvalConfig(backend="grid"))


def test_cli_scores_the_expert_drive_on_the_physics_backend_and_refuses_the_grid(tmp_path, capsys):
    js = tmp_path / "drive.json"
    code, out, err = run_main(capsys, "evaluate", "--policy", "expert-drive", "--backend", "physics", "--worlds", 12,
                              "--json", js)
    assert code == 0, err
    rec = json.loads(js.read_text())
    assert rec["episodes"] == 12 and rec["success_rate"] == 1.0 and rec["spl"] >= 0.95
    assert "expert-drive (physics)" in out
    code, out, err = run_main(capsys, "evaluate", "--policy", "expert-drive", "--worlds", 3, "--json", tmp_path / "g.json")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "--backend" in err
    assert not (tmp_path / "g.json").exists()

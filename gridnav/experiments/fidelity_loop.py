"""Closed loop beside the grid, for the fidelity study: policies trained on grid labels, run on
the grid, in dynamic physics, and in dynamic physics with sensor and actuation noise.

The policies (the A* expert as a reference, then each model) are fitted on a small dataset
labelled under ``no-corner-cut`` (the rule a circle can follow) and evaluated with
:func:`gridnav.evaluate.evaluate` on the same fresh worlds under three settings, named by backend
through the registry: ``grid``; ``physics`` (the study's :class:`physics.PhysicsConfig` without any noise);
``physics+noise`` (that config with this study's sensor, speed and heading noise). The metrics are
success rate, SPL and collision rate (fractions of episodes).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

from gridnav.dataset import DatasetConfig, generate_dataset
from gridnav.errors import ConfigError
from gridnav.features import check_feature_set
from gridnav.models import check_model_name
from gridnav.validate import check_int, check_number
from gridnav.world import WorldConfig

from physics.config import PhysicsConfig

SETTINGS = ("grid", "physics", "physics+noise")
METRICS = ("success_rate", "spl", "collision_rate")
RULE = "no-corner-cut"


@dataclass(frozen=True)
class ClosedLoopConfig:
    """What the closed-loop table measures. Validated on construction (ConfigError names the field)."""

    models: tuple = ("rf", "mlp")
    """Models trained on the grid labels (names of :mod:`gridnav.models`); the expert comes first."""
    train_runs: int = 300
    """Runs of the ``no-corner-cut`` training dataset (>= 1)."""
    worlds: int = 200
    """Fresh evaluation worlds per setting (>= 1), the same worlds for every policy and setting."""
    features: str = "dist+dir"
    """Feature set the models see."""
    sensor_noise_std: float = 0.05
    """``physics+noise``: sensor noise std, cells (>= 0)."""
    speed_noise_std: float = 0.1
    """``physics+noise``: relative speed noise std (>= 0)."""
    heading_noise_std: float = 0.05
    """``physics+noise``: heading noise std, radians (>= 0)."""

    def __post_init__(self):
        if isinstance(self.models, str) or not all(isinstance(m, str) for m in self.models):
            raise ConfigError("models", self.models, "a tuple of model names")
        for m in self.models:
            check_model_name(m)
        check_int("train_runs", self.train_runs, 1)
        check_int("worlds", self.worlds, 1)
        check_feature_set(self.features)
        for name in ("sensor_noise_std", "speed_noise_std", "heading_noise_std"):
            check_number(name, getattr(self, name), 0.0)

    @staticmethod
    def quiet(physics: PhysicsConfig) -> PhysicsConfig:
        """``physics`` without sensor or actuation noise."""
        return replace(physics, sensor_noise_std=0.0, speed_noise_std=0.0, heading_noise_std=0.0)

    def noisy(self, physics: PhysicsConfig) -> PhysicsConfig:
        """``physics`` with this study's sensor and actuation noise."""
        return replace(physics, sensor_noise_std=self.sensor_noise_std, speed_noise_std=self.speed_noise_std,
                       heading_noise_std=self.heading_noise_std)

    def to_dict(self) -> dict:
        return {"models": list(self.models), "train_runs": self.train_runs, "worlds": self.worlds,
                "features": self.features, "sensor_noise_std": self.sensor_noise_std,
                "speed_noise_std": self.speed_noise_std, "heading_noise_std": self.heading_noise_std}


def closed_loop_study(config: ClosedLoopConfig, physics: PhysicsConfig, world: WorldConfig | None = None,
                      seed: int = 0, progress: Callable[[int, int], None] | None = None) -> dict:
    """Train the models and run every policy under every setting.

    ``world``: how training and evaluation worlds are drawn (its diagonal rule is replaced by
    ``no-corner-cut``; None: the defaults). ``seed`` seeds the training dataset, the models and
    the evaluation worlds and noise streams. Returns ``{"config", "seed", "train_rows",
    "policies": {policy: {setting: {episodes, success_rate, spl, collision_rate}}}}``.
    """
    import physics as _physics  # noqa: F401  (registers the "physics" backend)

    from gridnav.dagger import fit
    from gridnav.evaluate import EvalConfig, ExpertPolicy, ModelPolicy, evaluate
    from gridnav.models import make_model

    wc = replace(world if world is not None else WorldConfig(), diagonal=RULE)
    data = generate_dataset(DatasetConfig(runs=config.train_runs, world=wc, seed=seed))
    policies = [ExpertPolicy()]
    for name in config.models:
        model = fit(lambda: make_model(name, random_state=seed), config.features, data)
        policies.append(ModelPolicy(model, config.features, name))
    evals = {"grid": EvalConfig(backend="grid", diagonal=RULE),
             "physics": EvalConfig(backend="physics", diagonal=RULE, options=config.quiet(physics)),
             "physics+noise": EvalConfig(backend="physics", diagonal=RULE, options=config.noisy(physics))}
    table, total, done = {}, len(policies) * len(SETTINGS), 0
    for policy in policies:
        row = table.setdefault(policy.name, {})
        for setting in SETTINGS:
            summary, _ = evaluate(policy, wc, config.worlds, seed, evals[setting])
            row[setting] = {"episodes": summary["episodes"], **{m: summary[m] for m in METRICS}}
            done += 1
            if progress is not None:
                progress(done, total)
    return {"config": config.to_dict(), "seed": seed, "train_rows": int(len(data)), "policies": table}

"""The fixed observation transform inside every gridnav RL policy: per column, constants of the
observation space and of the column's meaning, never statistics of the data, so a saved policy
(its JSON holds the transform) preprocesses exactly as it trained.

Column kinds:

- ``linear``: ``(x - offset) / scale``, the Box bounds mapped onto [-1, 1] (distance to goal,
  occupancy, sines and cosines);
- ``nearness``: ``2 / (1 + x) - 1`` for a sensor reading x >= 0 (free cells before the first
  blocked one): 1 when the neighbour is blocked, 0 one free cell, -> -1 far. A linear scaling
  of 0..19 would leave blocked (0) and free (1) only 0.1 apart, the one bit a move needs most;
- ``angle``: ``sin x, cos x`` of a bearing in radians (two outputs), so north is one point, not
  the two ends 0 and 2 pi of a range, and the score of a move toward the goal,
  cos(move - bearing), is linear in the outputs.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from ..errors import ConfigError
from ..features import feature_columns

KINDS = ("linear", "nearness", "angle")


def column_kinds(features: str, obs_dim: int, rays: int = 8) -> list[str]:
    """The kind of each observation column of feature set ``features`` with ``rays`` sensors
    (``patch``: all linear); columns past the feature set's (an env's extra ones, such as the
    continuous env's velocity) are linear."""
    if features == "patch":
        return ["linear"] * obs_dim
    cols = feature_columns(features, rays)
    if obs_dim < len(cols):
        raise ConfigError("obs_dim", obs_dim, f"at least the {len(cols)} columns of {features} with {rays} rays")
    kinds = ["nearness" if c.startswith("sensor_") else "angle" if c == "goal_direction" else "linear" for c in cols]
    return kinds + ["linear"] * (obs_dim - len(cols))


def transform_spec(observation_space, features: str, enabled: bool = True, rays: int = 8) -> dict:
    """The JSON-able transform of a Box observation space: ``offset``, ``scale`` (float32
    values as floats, exact), ``kinds`` (:func:`column_kinds`). ``enabled=False``: the identity
    (all linear, 0, 1)."""
    low = np.asarray(observation_space.low, dtype=np.float64)
    high = np.asarray(observation_space.high, dtype=np.float64)
    n = low.shape[0]
    if not enabled:
        return {"offset": [0.0] * n, "scale": [1.0] * n, "kinds": ["linear"] * n}
    half = (high - low) / 2
    offset = (low + half).astype(np.float32)
    scale = np.where(half > 0, half, 1.0).astype(np.float32)
    return {"offset": [float(v) for v in offset], "scale": [float(v) for v in scale],
            "kinds": column_kinds(features, n, rays)}


class ObsTransform(nn.Module):
    """The transform of a spec (see :func:`transform_spec`) as a torch module, float32; its
    constants are buffers outside the state dict (the policy's JSON holds them)."""

    def __init__(self, spec: dict):
        super().__init__()
        offset = np.asarray(spec["offset"], dtype=np.float32)
        scale = np.asarray(spec["scale"], dtype=np.float32)
        kinds = list(spec["kinds"])
        if not (offset.ndim == 1 and offset.shape == scale.shape and len(kinds) == offset.shape[0]):
            raise ConfigError("obs_transform", {k: len(v) for k, v in spec.items()}, "offset, scale, kinds of one length")
        if not (np.all(np.isfinite(offset)) and np.all(np.isfinite(scale))):
            raise ConfigError("obs_transform", "a non-finite offset or scale", "finite offsets and scales")
        if not np.all(scale != 0) or any(k not in KINDS for k in kinds):
            raise ConfigError("obs_transform", kinds, "non-zero scales and kinds among " + ", ".join(KINDS))
        self.spec = {"offset": [float(v) for v in offset], "scale": [float(v) for v in scale], "kinds": kinds}
        idx = lambda kind: torch.as_tensor([i for i, k in enumerate(kinds) if k == kind], dtype=torch.long)  # noqa: E731
        self.register_buffer("offset", torch.as_tensor(offset), persistent=False)
        self.register_buffer("scale", torch.as_tensor(scale), persistent=False)
        self.register_buffer("lin", idx("linear"), persistent=False)
        self.register_buffer("near", idx("nearness"), persistent=False)
        self.register_buffer("ang", idx("angle"), persistent=False)
        self.in_dim = len(kinds)
        self.out_dim = len(kinds) + int(self.ang.numel())

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        lin = (obs[:, self.lin] - self.offset[self.lin]) / self.scale[self.lin]
        near = 2.0 / (1.0 + obs[:, self.near]) - 1.0
        a = obs[:, self.ang]
        return torch.cat([lin, near, torch.sin(a), torch.cos(a)], dim=1)

"""RL policies as gridnav models: a small torch MLP saved as safetensors + JSON (never SB3's
zip, which unpickles objects on load), and a gridnav Policy for the closed-loop evaluation."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ..envs import GRID_ENV_ID
from ..envs.config import GridNavConfig, split_env_kwargs
from ..envs.grid_env import observe
from ..envs.worlds import world_tables
from ..errors import ConfigError, ModelFileError
from ..features import feature_matrix
from ..files import write_text_atomic
from ..policy import Policy
from .preprocess import ObsTransform

FORMAT = "gridnav-rl-policy"
FORMAT_VERSION = 1
WEIGHTS = "policy.safetensors"
META = "policy.json"
ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU}
SQUASHES = (None, "tanh", "clip")
"""How a PolicyNet's outputs become an action: None, the argmax over the 8 moves; ``tanh``
(SAC's squashed mean) or ``clip`` (PPO's Gaussian mean clipped to the Box [-1, 1]): a
continuous command."""


class PolicyNet(nn.Module):
    """Observation (float32, the env's vector) -> ``n_out`` action scores (PPO logits or DQN
    Q-values over the 8 moves); the greedy move is their argmax (ties to the lowest index, as
    torch.argmax). The observation first goes through the fixed transform ``transform`` (a
    spec of gridnav.rl.preprocess; None: the identity). A continuous-action policy has ``n_out``
    = the action dimension and ``squash`` ``tanh`` (SAC) or ``clip`` (PPO) in place of the
    argmax: its action is the deterministic command in [-1, 1]."""

    def __init__(self, obs_dim: int, hidden: tuple[int, ...], activation: str, transform: dict | None = None,
                 n_out: int = 8, squash: str | None = None):
        super().__init__()
        if squash not in SQUASHES:
            raise ConfigError("squash", squash, "None, tanh or clip")
        self.squash = squash
        spec = transform or {"offset": [0.0] * obs_dim, "scale": [1.0] * obs_dim, "kinds": ["linear"] * obs_dim}
        self.transform = ObsTransform(spec)
        layers: list[nn.Module] = []
        last = self.transform.out_dim
        for h in hidden:
            layers += [nn.Linear(last, h), ACTIVATIONS[activation]()]
            last = h
        layers.append(nn.Linear(last, n_out))
        self.net = nn.Sequential(*layers)
        self.obs_dim, self.hidden, self.activation, self.n_out = obs_dim, tuple(hidden), activation, n_out

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(self.transform(obs))

    @property
    def kind(self) -> str:
        """``discrete`` (moves) or ``box`` (continuous commands)."""
        return "discrete" if self.squash is None else "box"

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """Greedy moves (int64) for a batch of observations; a box policy: (N, n_out) float32
        commands in [-1, 1]."""
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32).reshape(-1, self.obs_dim))
        out = self.forward(x)
        if self.squash is None:
            return out.argmax(dim=1).numpy().astype(np.int64)
        out = torch.tanh(out) if self.squash == "tanh" else out.clamp(-1.0, 1.0)
        return out.numpy().astype(np.float32)


def from_sb3(model, algo: str) -> PolicyNet:
    """The acting part of a trained SB3 model as a PolicyNet with the very same weights and
    observation transform (the model's features extractor, see gridnav.rl.train)."""
    pol = model.policy
    squash = None
    if algo == "ppo":
        mlp = pol.mlp_extractor.policy_net
        head = pol.action_net
        linears = [m for m in mlp if isinstance(m, nn.Linear)] + [head]
        ext = pol.features_extractor if pol.share_features_extractor else pol.pi_features_extractor
        squash = None if hasattr(pol.action_space, "n") else "clip"
    elif algo == "sac":
        actor = pol.actor
        linears = [m for m in actor.latent_pi if isinstance(m, nn.Linear)] + [actor.mu]
        ext = actor.features_extractor
        squash = "tanh"
    else:
        linears = [m for m in pol.q_net.q_net if isinstance(m, nn.Linear)]
        ext = pol.q_net.features_extractor
    activation = "tanh" if isinstance(pol.activation_fn(), nn.Tanh) else "relu"
    tr = getattr(ext, "transform", None)
    obs_dim = int(pol.observation_space.shape[0])
    hidden = tuple(l.out_features for l in linears[:-1])
    net = PolicyNet(obs_dim, hidden, activation, None if tr is None else tr.spec, linears[-1].out_features, squash)
    mine = [m for m in net.net if isinstance(m, nn.Linear)]
    with torch.no_grad():
        for dst, src in zip(mine, linears):
            dst.weight.copy_(src.weight.detach().cpu())
            dst.bias.copy_(src.bias.detach().cpu())
    return net.eval()


def save_policy(net: PolicyNet, out_dir, env_kwargs: dict, info: dict | None = None,
                env_id: str = GRID_ENV_ID) -> Path:
    """Write ``policy.safetensors`` (the state dict: the linear layers) and ``policy.json``
    (format, architecture, the observation transform, env ID and kwargs, what trained
    it) into ``out_dir``; returns the directory. The JSON's float lists hold the float32
    constants exactly (float32 -> float64 -> text round-trips)."""
    from safetensors.torch import save_file

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / (WEIGHTS + ".tmp")
    save_file({k: v.contiguous() for k, v in net.state_dict().items()}, str(tmp))
    tmp.replace(out / WEIGHTS)
    meta = {"format": FORMAT, "version": FORMAT_VERSION, "kind": net.kind, "squash": net.squash,
            "obs_dim": net.obs_dim, "n_out": net.n_out, "hidden": list(net.hidden), "activation": net.activation,
            "obs_transform": net.transform.spec,
            "env": env_id, "env_kwargs": env_kwargs, "info": info or {}}
    write_text_atomic(out / META, json.dumps(meta, indent=2, sort_keys=True))
    return out


def load_policy(path) -> tuple[PolicyNet, dict]:
    """(net, metadata) from a directory written by :func:`save_policy`; ModelFileError when
    the files are missing or are not a gridnav RL policy."""
    from safetensors.torch import load_file

    d = Path(path)
    try:
        meta = json.loads((d / META).read_text())
    except (OSError, ValueError) as e:
        raise ModelFileError(f"{d}: no readable {META} ({e})") from None
    if meta.get("format") != FORMAT or meta.get("version") != FORMAT_VERSION:
        raise ModelFileError(f"{d}: not a {FORMAT} v{FORMAT_VERSION} directory")
    if meta.get("activation") not in ACTIVATIONS:
        raise ModelFileError(f"{d}: unknown activation {meta.get('activation')!r}")
    kind, squash = meta.get("kind", "discrete"), meta.get("squash")
    if (kind, squash) not in (("discrete", None), ("box", "tanh"), ("box", "clip")):
        raise ModelFileError(f"{d}: policy kind {kind!r} (squash {squash!r}) is not supported by this gridnav")
    try:
        net = PolicyNet(int(meta["obs_dim"]), tuple(int(h) for h in meta["hidden"]), meta["activation"],
                        meta["obs_transform"], int(meta.get("n_out", 8)), squash)
    except (KeyError, TypeError, ValueError, ConfigError) as e:
        raise ModelFileError(f"{d}: bad {META} ({e})") from None
    try:
        net.load_state_dict(load_file(str(d / WEIGHTS)))
    except (OSError, RuntimeError) as e:
        raise ModelFileError(f"{d}: cannot load {WEIGHTS} ({e})") from None
    return net.eval(), meta


class RLPolicy(Policy):
    """A loaded RL policy as a gridnav.evaluate Policy: builds the env's observation from the
    evaluation's columns (feature sets) or from the world around the cell (``patch``)."""

    memoryless = True  # greedy (argmax) on the current observation (feature set or world patch)

    def __init__(self, net: PolicyNet, env_kwargs: dict, name: str = "rl"):
        if net.kind != "discrete":
            raise ConfigError("policy", f"a {net.kind} policy",
                              "a policy of the 8 moves (a continuous one runs in physics.continuous.evaluate_continuous)")
        self.net = net
        grid_kwargs, extras = split_env_kwargs(env_kwargs)
        self.env_config = GridNavConfig(**grid_kwargs)
        # the env's keyword arguments beyond the grid's (a backend's settings it was trained
        # with), for the layer that drives it to read
        self.env_extras = extras
        self.name = name

    @classmethod
    def load(cls, path, name: str | None = None) -> "RLPolicy":
        net, meta = load_policy(path)
        return cls(net, meta["env_kwargs"], name or f"rl-{meta['info'].get('algo', 'policy')}")

    def reset(self, worlds, diagonal, first_index=0):
        if self.env_config.features == "patch":
            self._tables = [world_tables(w, diagonal) for w in worlds]

    def observations(self, obs: dict, episodes: np.ndarray) -> np.ndarray:
        cfg = self.env_config
        if cfg.features != "patch":
            return feature_matrix(obs, cfg.features, cfg.rays).astype(np.float32)
        return np.stack([observe(cfg, self._tables[e], (int(obs["cell_x"][k]), int(obs["cell_y"][k])))
                         for k, e in enumerate(episodes)])

    def act(self, obs, episodes):
        return self.net.act(self.observations(obs, np.asarray(episodes)))

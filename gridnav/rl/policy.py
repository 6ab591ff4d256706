"""RL policies as gridnav models: a small torch MLP saved as safetensors + JSON (never SB3's
zip, which unpickles objects on load), and a gridnav Policy for the closed-loop evaluation."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ..directions import rule_code
from ..envs import CONTINUOUS_ENV_ID, GRID_ENV_ID, PHYSICS_ENV_ID
from ..envs.config import GridNavConfig, split_env_kwargs
from ..envs.grid_env import observe
from ..envs.worlds import world_tables
from ..errors import ConfigError, ModelFileError
from ..features import feature_matrix
from ..legality import legal_moves
from ..sensors import lattice_readings
from ..files import read_json, write_text_atomic
from ..policy import Policy
from .config import validate_env_kwargs
from .preprocess import ObsTransform
from .recurrent import ACTIVATIONS, RecurrentPolicyNet, lstm_parameters, recurrent_from_sb3

ENV_IDS = (GRID_ENV_ID, PHYSICS_ENV_ID, CONTINUOUS_ENV_ID)
"""The environments a policy folder may name."""

FORMAT = "gridnav-rl-policy"
FORMAT_VERSION = 1
WEIGHTS = "policy.safetensors"
META = "policy.json"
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
                 n_out: int = 8, squash: str | None = None, masked: bool = False):
        super().__init__()
        if masked and squash is not None:
            raise ConfigError("masked", masked, "False for a continuous-command policy (masking picks among the 8 moves)")
        self.masked = bool(masked)
        """Whether the policy acts only among the moves its rays show legal (gridnav.rl.masking;
        applied by :class:`RLPolicy`, which knows the episode's diagonal rule)."""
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
    def act(self, obs: np.ndarray, legal: np.ndarray | None = None) -> np.ndarray:
        """Greedy moves (int64) for a batch of observations (``legal`` (N, 8) bool: the best
        among those); a box policy: (N, n_out) float32 commands in [-1, 1]."""
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32).reshape(-1, self.obs_dim))
        out = self.forward(x)
        if self.squash is None:
            if legal is not None:
                return np.where(legal, out.numpy(), -np.inf).argmax(axis=1).astype(np.int64)
            return out.argmax(dim=1).numpy().astype(np.int64)
        out = torch.tanh(out) if self.squash == "tanh" else out.clamp(-1.0, 1.0)
        return out.numpy().astype(np.float32)


def from_sb3(model, algo: str, masked: bool = False) -> PolicyNet | RecurrentPolicyNet:
    """The acting part of a trained SB3 (or sb3-contrib) model as a PolicyNet (recurrent-ppo: a
    RecurrentPolicyNet) with the very same weights and observation transform (the model's
    features extractor, see gridnav.rl.train); ``masked`` is recorded on it."""
    if algo == "recurrent-ppo":
        return recurrent_from_sb3(model, masked)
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
    net = PolicyNet(obs_dim, hidden, activation, None if tr is None else tr.spec, linears[-1].out_features, squash,
                    masked)
    mine = [m for m in net.net if isinstance(m, nn.Linear)]
    with torch.no_grad():
        for dst, src in zip(mine, linears):
            dst.weight.copy_(src.weight.detach().cpu())
            dst.bias.copy_(src.bias.detach().cpu())
    return net.eval()


def save_policy(net: PolicyNet | RecurrentPolicyNet, out_dir, env_kwargs: dict, info: dict | None = None,
                env_id: str = GRID_ENV_ID) -> Path:
    """Write ``policy.safetensors`` (the state dict: the linear layers; a recurrent net's LSTM
    tensors too) and ``policy.json`` (format, architecture, the observation transform, whether
    it is masked, the LSTM of a recurrent one, env ID and kwargs, what trained it) into
    ``out_dir``; returns the directory. The JSON's float lists hold the float32 constants
    exactly (float32 -> float64 -> text round-trips)."""
    from safetensors.torch import save_file

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / (WEIGHTS + ".tmp")
    save_file({k: v.contiguous() for k, v in net.state_dict().items()}, str(tmp))
    tmp.replace(out / WEIGHTS)
    meta = {"format": FORMAT, "version": FORMAT_VERSION, "kind": net.kind, "squash": net.squash,
            "obs_dim": net.obs_dim, "n_out": net.n_out, "hidden": list(net.hidden), "activation": net.activation,
            "obs_transform": net.transform.spec,
            "env": env_id, "env_kwargs": env_kwargs, "info": info or {}, "masked": net.masked,
            "recurrent": ({"lstm_hidden": net.lstm_hidden, "lstm_layers": net.lstm_layers}
                          if isinstance(net, RecurrentPolicyNet) else None)}
    write_text_atomic(out / META, json.dumps(meta, indent=2, sort_keys=True))
    return out


MAX_OBS_DIM = 2**22
"""The largest observation a policy folder may declare (a 2001 x 2001 patch fits)."""
MAX_HIDDEN, MAX_LAYERS, MAX_PARAMETERS = 4096, 8, 2**26
"""Bounds of a policy folder's network, checked before anything is allocated: units per
hidden layer, hidden layers, and weights in all (256 MiB of float32)."""
MAX_LSTM_HIDDEN, MAX_LSTM_LAYERS = 1024, 4
"""Bounds of a recurrent policy folder's LSTM: units per layer, layers."""
_META_FIELDS = ("format", "version", "kind", "squash", "obs_dim", "n_out", "hidden", "activation", "obs_transform",
                "env", "env_kwargs", "info")
_OPTIONAL_FIELDS = {"masked": False, "recurrent": None}
"""Fields a folder may leave out (written by later gridnav versions; their values when absent)."""


def _is_int(v, lo: int, hi: int) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and lo <= v <= hi


def check_policy_meta(meta, d: Path) -> None:
    """Every field of a ``policy.json`` typed and ranged, and the network it declares bounded;
    ModelFileError naming the first bad field."""
    def bad(name, why):
        return ModelFileError(f"{d}: {META} field {name!r} {why}")

    if not isinstance(meta, dict) or meta.get("format") != FORMAT or meta.get("version") != FORMAT_VERSION:
        raise ModelFileError(f"{d}: not a {FORMAT} v{FORMAT_VERSION} directory")
    for name in sorted((set(_META_FIELDS) ^ set(meta)) - set(_OPTIONAL_FIELDS)):
        raise bad(name, "is unknown" if name in meta else "is missing")
    for name, absent in _OPTIONAL_FIELDS.items():
        meta.setdefault(name, absent)
    if not isinstance(meta["masked"], bool):
        raise bad("masked", "is not true or false")
    rec = meta["recurrent"]
    if rec is not None and not (isinstance(rec, dict) and set(rec) == {"lstm_hidden", "lstm_layers"}):
        raise bad("recurrent", "is not null or an object of lstm_hidden and lstm_layers")
    if rec is not None and not _is_int(rec["lstm_hidden"], 1, MAX_LSTM_HIDDEN):
        raise bad("recurrent", f"lstm_hidden is not an integer in [1, {MAX_LSTM_HIDDEN}]")
    if rec is not None and not _is_int(rec["lstm_layers"], 1, MAX_LSTM_LAYERS):
        raise bad("recurrent", f"lstm_layers is not an integer in [1, {MAX_LSTM_LAYERS}]")
    if (meta["masked"] or rec is not None) and meta["kind"] != "discrete":
        raise bad("kind", "is not discrete, but the policy is masked or recurrent (both act among the 8 moves)")
    if (meta["kind"], meta["squash"]) not in (("discrete", None), ("box", "tanh"), ("box", "clip")):
        raise ModelFileError(f"{d}: policy kind {meta['kind']!r} (squash {meta['squash']!r}) is not supported by this gridnav")
    if meta["activation"] not in ACTIVATIONS:
        raise bad("activation", f"is {meta['activation']!r}, not one of " + ", ".join(ACTIVATIONS))
    if not _is_int(meta["obs_dim"], 1, MAX_OBS_DIM):
        raise bad("obs_dim", f"is not an integer in [1, {MAX_OBS_DIM}]")
    if not (_is_int(meta["n_out"], 8, 8) if meta["kind"] == "discrete" else _is_int(meta["n_out"], 1, 8)):
        raise bad("n_out", "is not 8 (a discrete policy) or an integer in [1, 8] (a continuous one)")
    hidden = meta["hidden"]
    if not (isinstance(hidden, list) and len(hidden) <= MAX_LAYERS and all(_is_int(h, 1, MAX_HIDDEN) for h in hidden)):
        raise bad("hidden", f"is not a list of at most {MAX_LAYERS} integers in [1, {MAX_HIDDEN}]")
    widths = [2 * meta["obs_dim"], *hidden, meta["n_out"]]  # an angle input can double the input width
    weights = sum((a + 1) * b for a, b in zip(widths, widths[1:]))
    if rec is not None:  # two LSTMs (actor, critic) and two heads after them
        h = rec["lstm_hidden"]
        heads = [h, *hidden]
        weights = (2 * lstm_parameters(2 * meta["obs_dim"], h, rec["lstm_layers"])
                   + sum((a + 1) * b for a, b in zip(heads, heads[1:])) * 2 + (heads[-1] + 1) * 9)
    if weights > MAX_PARAMETERS:
        raise bad("hidden", f"declares a network of more than {MAX_PARAMETERS} weights")
    for name, kind in (("env", str), ("env_kwargs", dict), ("info", dict)):
        if not isinstance(meta[name], kind):
            raise bad(name, f"is not a {kind.__name__}")
    if not (meta["obs_transform"] is None or isinstance(meta["obs_transform"], dict)):
        raise bad("obs_transform", "is not an object or null")
    if meta["env"] not in ENV_IDS:
        raise bad("env", f"is {meta['env']!r}, not one of " + ", ".join(ENV_IDS))
    try:
        validate_env_kwargs(meta["env"], meta["env_kwargs"])
        grid = GridNavConfig(**split_env_kwargs(meta["env_kwargs"])[0])
    except (ConfigError, TypeError) as e:
        raise bad("env_kwargs", f"is not {meta['env']}'s ({e})") from None
    if meta["kind"] == "discrete" and grid.obs_size != meta["obs_dim"]:
        raise bad("obs_dim", f"is {meta['obs_dim']}, but its env_kwargs observe {grid.obs_size} values")


def _load_weights(net: nn.Module, path: Path, d: Path) -> None:
    """The weights file into ``net``, after its header shows the shapes and dtype ``net``
    expects; ModelFileError for anything else (truncated, pickled, other shapes, non-finite)."""
    from safetensors import SafetensorError, safe_open
    from safetensors.torch import load_file

    want = {k: tuple(v.shape) for k, v in net.state_dict().items()}
    try:
        with safe_open(str(path), "pt") as f:
            have = {k: tuple(f.get_slice(k).get_shape()) for k in f.keys()}
            dtypes = {f.get_slice(k).get_dtype() for k in f.keys()}
        if have != want or dtypes != {"F32"}:
            raise ModelFileError(f"{d}: {WEIGHTS} holds other tensors than its {META} declares")
        state = load_file(str(path))
    except (OSError, RuntimeError, ValueError, SafetensorError) as e:
        if isinstance(e, ModelFileError):
            raise
        raise ModelFileError(f"{d}: cannot load {WEIGHTS} ({type(e).__name__})") from None
    if not all(torch.isfinite(t).all() for t in state.values()):
        raise ModelFileError(f"{d}: {WEIGHTS} holds NaN or infinite weights")
    net.load_state_dict(state)


def load_policy(path) -> tuple[PolicyNet | RecurrentPolicyNet, dict]:
    """(net, metadata) from a directory written by :func:`save_policy` (a recurrent folder: a
    RecurrentPolicyNet); ModelFileError when the files are missing, are not a gridnav RL
    policy, or disagree with each other."""
    d = Path(path)
    meta = read_json(d / META, ModelFileError, META, "policy")
    check_policy_meta(meta, d)
    rec = meta["recurrent"]
    try:
        if rec is None:
            net = PolicyNet(meta["obs_dim"], tuple(meta["hidden"]), meta["activation"], meta["obs_transform"],
                            meta["n_out"], meta["squash"], meta["masked"])
        else:
            net = RecurrentPolicyNet(meta["obs_dim"], rec["lstm_hidden"], rec["lstm_layers"], tuple(meta["hidden"]),
                                     meta["activation"], meta["obs_transform"], meta["masked"])
    except (KeyError, TypeError, ValueError, ConfigError) as e:
        raise ModelFileError(f"{d}: bad {META} field 'obs_transform' ({e})") from None
    if net.transform.in_dim != meta["obs_dim"]:
        raise ModelFileError(f"{d}: bad {META} field 'obs_transform' (it transforms {net.transform.in_dim} values, "
                             f"obs_dim is {meta['obs_dim']})")
    _load_weights(net, d / WEIGHTS, d)
    return net.eval(), meta


class RLPolicy(Policy):
    """A loaded RL policy as a gridnav.evaluate Policy: builds the env's observation from the
    evaluation's columns (feature sets) or from the world around the cell (``patch``). A masked
    net (``net.masked``) moves only among the moves the rays show legal under the episode's
    diagonal rule (:func:`gridnav.legality.mask_illegal`, the rule it trained with), so it never
    attempts a move its rays show blocked."""

    memoryless = True  # greedy (argmax) on the current observation (feature set or world patch)

    def __init__(self, net: PolicyNet, env_kwargs: dict, name: str = "rl"):
        if net.kind != "discrete":
            raise ConfigError("policy", f"a {net.kind} policy",
                              "a policy of the 8 moves (a continuous one is a ContinuousRLPolicy)")
        self.net = net
        grid_kwargs, extras = split_env_kwargs(env_kwargs)
        self.env_config = GridNavConfig(**grid_kwargs)
        # the env's keyword arguments beyond the grid's (a backend's settings it was trained
        # with), for the layer that drives it to read
        self.env_extras = extras
        self.name = name

    @classmethod
    def load(cls, path, name: str | None = None) -> "RLPolicy":
        return cls.of(*load_policy(path), name)

    @classmethod
    def of(cls, net: PolicyNet | RecurrentPolicyNet, meta: dict, name: str | None = None) -> "Policy":
        """The policy of a loaded folder (:func:`load_policy`'s net and metadata): a
        :class:`RecurrentRLPolicy` for a recurrent net, a :class:`ContinuousRLPolicy` for a
        velocity-command one."""
        name = name or f"rl-{meta['info'].get('algo', 'policy')}"
        if isinstance(net, PolicyNet) and net.kind == "box":
            return ContinuousRLPolicy(net, meta["env_kwargs"], name)
        kind = RecurrentRLPolicy if isinstance(net, RecurrentPolicyNet) else cls
        return kind(net, meta["env_kwargs"], name)

    def reset(self, worlds, diagonal, first_index=0):
        self._rule = rule_code(diagonal)
        if self.env_config.features == "patch":
            self._tables = [world_tables(w, diagonal) for w in worlds]
            self._observed = _covering(self.env_config, worlds)

    def legal(self, obs: dict) -> np.ndarray | None:
        """(N, 8) bool: the moves the rows' rays show legal under the episode's diagonal rule
        (gridnav.legality, as :func:`gridnav.legality.mask_illegal`); None for an unmasked net."""
        return legal_moves(lattice_readings(obs), self._rule) if self.net.masked else None

    def observations(self, obs: dict, episodes: np.ndarray) -> np.ndarray:
        cfg = self.env_config
        if cfg.features != "patch":
            return feature_matrix(obs, cfg.features, cfg.rays).astype(np.float32)
        return np.stack([observe(self._observed, self._tables[e], (int(obs["cell_x"][k]), int(obs["cell_y"][k])))
                         for k, e in enumerate(episodes)])

    def act(self, obs, episodes):
        return self.net.act(self.observations(obs, np.asarray(episodes)), self.legal(obs))


def _covering(config: GridNavConfig, worlds) -> GridNavConfig:
    """``config``, or for worlds with a side longer than its worlds' (a policy trained on 20 x 20
    worlds driving on a 9 x 23 map) the same observation over that longer side: the patch's
    goal features are looked up by goal offset in a table that must hold every offset of the
    world, and an offset has the same features in any table that holds it."""
    side = max([config.side] + [max(w.occupancy.shape) for w in worlds])
    return config if side == config.side else replace(config, size=side, map=None, num_worlds=0)


class RecurrentRLPolicy(RLPolicy):
    """A loaded recurrent RL policy (``gridnav rl --algo recurrent-ppo``): episode i keeps its
    own LSTM state, zero at its start (:meth:`reset`), so lockstep and one-at-a-time evaluation
    give the same moves; masked as :class:`RLPolicy` when its net is."""

    memoryless = False  # its LSTM state is the episode's past (no loop rule)

    def reset(self, worlds, diagonal, first_index=0):
        super().reset(worlds, diagonal, first_index)
        self._h, self._c = self.net.initial_state(len(worlds))

    def act(self, obs, episodes):
        episodes = np.asarray(episodes, dtype=np.int64)
        moves, (h, c) = self.net.act(self.observations(obs, episodes), (self._h[:, episodes], self._c[:, episodes]),
                                     self.legal(obs))
        self._h[:, episodes], self._c[:, episodes] = h, c
        return moves


class ContinuousRLPolicy(Policy):
    """A loaded velocity-command RL policy (SAC or PPO on gridnav/PhysicsNavContinuous-v0) as a
    gridnav.evaluate Policy: :meth:`command` maps the continuous env's observation vectors to
    its greedy commands, row by row (a batched float32 matmul can differ in the last bit with
    the batch size, which the dynamics would amplify). A backend's ``drive`` runner asks it
    (``gridnav evaluate --backend physics``); ``env_kwargs`` are the env it was trained on."""

    continuous = True

    def __init__(self, net: PolicyNet, env_kwargs: dict, name: str = "rl"):
        if net.kind != "box":
            raise ConfigError("policy", f"a {net.kind} policy", "a velocity-command (box) policy")
        self.net = net
        self.env_kwargs = dict(env_kwargs)
        grid_kwargs, self.env_extras = split_env_kwargs(env_kwargs)
        self.env_config = GridNavConfig(**grid_kwargs)
        self.name = name

    def command(self, obs, episodes, positions):
        obs = np.asarray(obs, dtype=np.float32)
        return np.concatenate([self.net.act(obs[k:k + 1]) for k in range(obs.shape[0])]).astype(np.float64)

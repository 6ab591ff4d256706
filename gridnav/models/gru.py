"""A recurrent memory policy: a torch GRU over the robot's observation history.

Why not a classifier of :mod:`gridnav.models.registry`: those map one feature row to one move;
a GRU's move depends on the whole episode so far, so it needs sequences to train on and a hidden
state per episode to act. It therefore has its own small interface here: :func:`step_features`
(observations -> per-step inputs), :func:`fit_gru` (sequences -> a :class:`GRUModel`),
:class:`GRUPolicy` (lockstep evaluation, one hidden state per episode), :func:`save_gru` /
:func:`load_gru` (safetensors weights + a JSON manifest, no pickle).

Per-step inputs (``STEP_FEATURES``): the 8 readings and distance_to_goal (cells), sin and cos of
goal_direction, the displacement from the episode's first cell (cells), all standardised with the
training set's mean and spread, and a one-hot of the previous executed move (a 9th slot: none
yet). Network: Linear(in, 64) + tanh -> GRU(64, hidden) -> Linear(hidden, 8).

Training, as sequence models are trained: each episode is one sequence; a batch is padded to its
longest and a mask drops the padded steps (and the unlabelled ones, label -1) from the
cross-entropy; truncated back-propagation through time cuts each batch into chunks of ``tbptt``
steps and carries the hidden state between chunks without its gradient. Seeded: the same
sequences and config give the same weights.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError, ModelFileError
from ..directions import rule_code
from ..files import jsonable, read_json, write_text_atomic
from ..legality import mask_illegal
from ..policy import Policy
from ..sensors import lattice_readings
from ..validate import MAX_MODEL_SEED, check_int, check_number

KIND = "gridnav-gru"
WEIGHTS = "gru.safetensors"
MANIFEST = "manifest.json"
CONTINUOUS = [f"sensor_{i}" for i in range(8)] + ["distance_to_goal", "goal_sin", "goal_cos", "from_start_x",
                                                  "from_start_y"]
STEP_FEATURES = CONTINUOUS + [f"previous_{i}" for i in range(9)]
"""The per-step input columns, in order (previous_8 = no move yet)."""


@dataclass(frozen=True)
class GRUConfig:
    """Network size and training schedule."""

    hidden: int = 128
    embed: int = 64
    epochs: int = 12
    batch: int = 64
    """Sequences per mini-batch."""
    tbptt: int = 32
    """Steps per truncated back-propagation chunk."""
    lr: float = 3e-3
    clip: float = 1.0
    seed: int = 0
    threads: int = 1
    """torch CPU threads while fitting (restored afterwards)."""

    def __post_init__(self):
        for f, most in (("hidden", 1024), ("embed", 1024), ("epochs", 10_000), ("batch", 10**6), ("tbptt", 10_000),
                        ("threads", 256)):
            check_int(f, getattr(self, f), 1, most)
        check_number("lr", self.lr, 0.0, 10.0, lo_open=True)
        check_number("clip", self.clip, 0.0, 1e6, lo_open=True)
        check_int("seed", self.seed, 0, MAX_MODEL_SEED)


def step_features(obs, start_x, start_y, previous) -> np.ndarray:
    """(N, 13) raw continuous inputs + (N, 9) previous-move one-hot -> (N, 22) float32, unscaled.
    ``start_x/start_y`` are each row's first cell, ``previous`` its last executed move (-1: none)."""
    d = np.asarray(obs["goal_direction"], dtype=np.float64)
    cols = list(lattice_readings(obs).T)  # the 8 lattice rays of an 8-, 16- or 32-ray observation
    cols += [np.asarray(obs["distance_to_goal"], dtype=np.float64), np.sin(d), np.cos(d),
             np.asarray(obs["cell_x"], dtype=np.float64) - start_x, np.asarray(obs["cell_y"], dtype=np.float64) - start_y]
    prev = np.asarray(previous, dtype=np.int64)
    onehot = np.zeros((len(prev), 9))
    onehot[np.arange(len(prev)), np.where(prev < 0, 8, prev)] = 1.0
    return np.column_stack(cols + [onehot]).astype(np.float32)


def _net(n_in: int, config: GRUConfig):
    import torch

    class Net(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.embed = torch.nn.Linear(n_in, config.embed)
            self.gru = torch.nn.GRU(config.embed, config.hidden, batch_first=True)
            self.head = torch.nn.Linear(config.hidden, 8)

        def forward(self, x, h=None):
            """x (B, T, in) -> logits (B, T, 8), last hidden (1, B, hidden)."""
            y, h = self.gru(torch.tanh(self.embed(x)), h)
            return self.head(y), h

    return Net()


class GRUModel:
    """A fitted GRU with its input scaling."""

    def __init__(self, net, mean: np.ndarray, scale: np.ndarray, config: GRUConfig, meta: dict | None = None):
        self.net, self.mean, self.scale, self.config = net, mean.astype(np.float32), scale.astype(np.float32), config
        self.meta = dict(meta or {})
        self.model_name = "gru"
        self.feature_set = "gru"

    def scale_inputs(self, x: np.ndarray) -> np.ndarray:
        x = np.array(x, dtype=np.float32, copy=True)
        k = len(CONTINUOUS)
        x[..., :k] = (x[..., :k] - self.mean) / self.scale
        return x

    def logits(self, sequences) -> list[np.ndarray]:
        """Per-step logits of each raw sequence (T_i, 22), run as one padded batch."""
        import torch

        x, lengths = pad([self.scale_inputs(s) for s in sequences])
        with torch.no_grad():
            out, _ = self.net(torch.from_numpy(x))
        out = out.numpy()
        return [out[i, :n] for i, n in enumerate(lengths)]

    def step(self, x: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One step for a batch: raw inputs (B, 22), hidden (B, hidden) -> logits (B, 8), new hidden."""
        import torch

        with torch.no_grad():
            out, hn = self.net(torch.from_numpy(self.scale_inputs(x))[:, None, :], torch.from_numpy(h)[None])
        return out[:, 0].numpy(), hn[0].numpy()


def pad(sequences, fill: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Right-pad sequences (T_i, F) to (B, max T, F); returns the batch and the lengths."""
    lengths = np.array([len(s) for s in sequences], dtype=np.int64)
    f = sequences[0].shape[1]
    out = np.full((len(sequences), int(lengths.max()), f), fill, dtype=np.float32)
    for i, s in enumerate(sequences):
        out[i, :len(s)] = s
    return out, lengths


def fit_gru(sequences, labels, config: GRUConfig = GRUConfig(), progress=None, init: GRUModel | None = None,
            epochs: int | None = None) -> GRUModel:
    """Fit on raw step-feature sequences (T_i, 22) and their label sequences (T_i,) of moves
    0..7 (-1: not scored). ``progress(epoch, epochs, loss)`` is called after each epoch. With
    ``init`` training goes on from a copy of that model (its weights and input scaling) for
    ``epochs`` (default ``config.epochs``) epochs: DAgger's refit, warm-started."""
    import copy

    import torch

    if not sequences:
        raise ValueError("fit_gru: no sequences")
    epochs = config.epochs if epochs is None else epochs
    threads = torch.get_num_threads()
    torch.set_num_threads(config.threads)
    try:
        torch.manual_seed(config.seed)
        if init is None:
            flat = np.concatenate(sequences)[:, :len(CONTINUOUS)]
            mean, scale = flat.mean(axis=0), flat.std(axis=0)
            scale = np.where(scale > 1e-6, scale, 1.0)
            net = _net(sequences[0].shape[1], config)
        else:
            mean, scale, net = init.mean, init.scale, copy.deepcopy(init.net)
            net.train()
        model = GRUModel(net, mean, scale, config)
        opt = torch.optim.Adam(net.parameters(), lr=config.lr)
        rng = np.random.default_rng(config.seed)
        xs = [model.scale_inputs(s) for s in sequences]
        ys = [np.asarray(y, dtype=np.int64) for y in labels]
        order = np.argsort([len(s) for s in xs], kind="stable")  # batches of similar lengths pad little
        batches = [order[i:i + config.batch] for i in range(0, len(order), config.batch)]
        loss_fn = torch.nn.CrossEntropyLoss(reduction="sum")
        for epoch in range(epochs):
            total, count = 0.0, 0
            for b in rng.permutation(len(batches)):
                idx = batches[b]
                x, lengths = pad([xs[i] for i in idx])
                y = np.full(x.shape[:2], -1, dtype=np.int64)
                for j, i in enumerate(idx):
                    y[j, :lengths[j]] = ys[i]
                xt, yt = torch.from_numpy(x), torch.from_numpy(y)
                h = None
                for t0 in range(0, x.shape[1], config.tbptt):
                    out, h = net(xt[:, t0:t0 + config.tbptt], h)
                    h = h.detach()  # truncated BPTT: the state goes on, its gradient does not
                    yc = yt[:, t0:t0 + config.tbptt]
                    mask = yc >= 0
                    if not mask.any():
                        continue
                    loss = loss_fn(out[mask], yc[mask])
                    opt.zero_grad()
                    (loss / mask.sum()).backward()
                    torch.nn.utils.clip_grad_norm_(net.parameters(), config.clip)
                    opt.step()
                    total, count = total + float(loss.detach()), count + int(mask.sum())
            if progress is not None:
                progress(epoch + 1, epochs, total / max(count, 1))
    finally:
        torch.set_num_threads(threads)
    net.eval()
    return model


class GRUPolicy(Policy):
    """A GRU driving every episode of a batch; episode i keeps its own hidden state, first cell
    and previous move, so lockstep and one-at-a-time evaluation give the same moves."""

    memoryless = False  # its hidden state is the episode's past (no loop rule)

    def __init__(self, model: GRUModel, name: str = "gru", mask_blocked: bool = True):
        """``mask_blocked``: choose the most likely move among those the rays show legal under the
        episode's diagonal rule (:func:`gridnav.legality.free_neighbour_mask`: a move into
        a neighbour that reads 0, or past a blocked corner under no-corner-cut, is never taken;
        invalid-action masking), else the argmax."""
        self.model, self.name, self.mask_blocked = model, name, mask_blocked

    def reset(self, worlds, diagonal, first_index=0):
        self._rule = rule_code(diagonal)
        n = len(worlds)
        self._h = np.zeros((n, self.model.config.hidden), dtype=np.float32)
        self._prev = np.full(n, -1, dtype=np.int64)
        self._start = np.full((n, 2), np.nan)

    def features(self, obs, episodes) -> np.ndarray:
        """The raw step inputs of the rows (remembering each new episode's first cell)."""
        episodes = np.asarray(episodes, dtype=np.int64)
        fresh = np.isnan(self._start[episodes, 0])
        if fresh.any():
            self._start[episodes[fresh]] = np.column_stack([obs["cell_x"], obs["cell_y"]])[fresh]
        s = self._start[episodes]
        return step_features(obs, s[:, 0], s[:, 1], self._prev[episodes])

    def act(self, obs, episodes):
        episodes = np.asarray(episodes, dtype=np.int64)
        logits, h = self.model.step(self.features(obs, episodes), self._h[episodes])
        self._h[episodes] = h
        if self.mask_blocked:
            logits = mask_illegal(logits, obs, self._rule)
        moves = np.argmax(logits, axis=1).astype(np.int64)
        self._prev[episodes] = moves
        return moves

    def executed(self, episodes, moves) -> None:
        """Tell the policy which moves were really taken (a DAgger mixture may override it)."""
        self._prev[np.asarray(episodes, dtype=np.int64)] = np.asarray(moves, dtype=np.int64)


# ----------------------------------------------------------------------------- files

def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def save_gru(model: GRUModel, folder, train_config: dict | None = None) -> Path:
    """Write ``folder/gru.safetensors`` (weights, input mean and scale) and ``manifest.json``."""
    from safetensors.torch import save_file

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    import torch

    tensors = {k: v.detach().contiguous() for k, v in model.net.state_dict().items()}
    tensors["input_mean"] = torch.from_numpy(model.mean)
    tensors["input_scale"] = torch.from_numpy(model.scale)
    save_file(tensors, str(folder / WEIGHTS))
    manifest = {"format": KIND, "format_version": 1, "model_name": "gru", "feature_set": "gru",
                "step_features": STEP_FEATURES, "config": asdict(model.config),
                "train_config": jsonable(train_config or model.meta), "sha256": {WEIGHTS: _sha256(folder / WEIGHTS)}}
    write_text_atomic(folder / MANIFEST, json.dumps(manifest, indent=2) + "\n")
    return folder


def is_gru_folder(folder) -> bool:
    """Whether ``folder`` is meant as a GRU model: it holds the GRU's weights file, or a
    manifest of the GRU's format (the contents are checked when it loads)."""
    folder = Path(folder)
    if (folder / WEIGHTS).exists():
        return True
    try:
        manifest = read_json(folder / MANIFEST, ModelFileError, MANIFEST, "GRU model")
    except ModelFileError:
        return False
    return isinstance(manifest, dict) and manifest.get("format") == KIND


_MANIFEST_FIELDS = ("format", "format_version", "model_name", "feature_set", "step_features", "config",
                    "train_config", "sha256")


def _check_manifest(m, folder: Path) -> GRUConfig:
    """Every field of a GRU manifest typed and ranged; its GRUConfig. ModelFileError naming
    the first bad field."""
    def bad(name, why):
        return ModelFileError(f"{folder}: {MANIFEST} field {name!r} {why}")

    if not isinstance(m, dict) or m.get("format") != KIND:
        raise ModelFileError(f"{folder}: not a GRU model ({MANIFEST} is not a {KIND} manifest)")
    for name in sorted(set(_MANIFEST_FIELDS) ^ set(m)):
        raise bad(name, "is unknown" if name in m else "is missing")
    for name, want in (("format_version", 1), ("model_name", "gru"), ("feature_set", "gru"),
                       ("step_features", STEP_FEATURES)):
        if m[name] != want:
            raise bad(name, f"is not {want!r}" if name != "step_features" else "differs from this gridnav's step features")
    sha = m["sha256"]
    if not (isinstance(sha, dict) and set(sha) == {WEIGHTS} and isinstance(sha[WEIGHTS], str)
            and len(sha[WEIGHTS]) == 64 and all(c in "0123456789abcdef" for c in sha[WEIGHTS])):
        raise bad("sha256", f"is not {{{WEIGHTS!r}: a sha256 hex digest}}")
    if not (m["train_config"] is None or isinstance(m["train_config"], dict)):
        raise bad("train_config", "is not an object or null")
    if not isinstance(m["config"], dict) or set(m["config"]) - set(GRUConfig.__dataclass_fields__):
        raise bad("config", "is not an object of GRUConfig fields (" + ", ".join(GRUConfig.__dataclass_fields__) + ")")
    try:
        return GRUConfig(**m["config"])
    except ConfigError as e:
        raise bad("config", f"holds a bad value ({e})") from None


def load_gru(folder) -> GRUModel:
    """A :class:`GRUModel` from :func:`save_gru`'s folder (the weights' hash is checked)."""
    from safetensors import SafetensorError
    from safetensors.numpy import load_file

    folder = Path(folder)
    manifest = read_json(folder / MANIFEST, ModelFileError, MANIFEST, "GRU model")
    config = _check_manifest(manifest, folder)
    w = folder / WEIGHTS
    if not w.is_file() or _sha256(w) != manifest["sha256"][WEIGHTS]:
        raise ModelFileError(f"{folder}: {WEIGHTS} is missing or does not match the manifest's sha256")
    import torch

    net = _net(len(STEP_FEATURES), config)  # bounded by GRUConfig: at most a few million weights
    want = {k: tuple(v.shape) for k, v in net.state_dict().items()}
    want.update(input_mean=(len(CONTINUOUS),), input_scale=(len(CONTINUOUS),))
    try:
        arrays = load_file(str(w))
    except (OSError, ValueError, SafetensorError) as e:
        raise ModelFileError(f"{folder}: cannot load {WEIGHTS} ({type(e).__name__})") from None
    if {k: a.shape for k, a in arrays.items()} != want or any(a.dtype != np.float32 for a in arrays.values()):
        raise ModelFileError(f"{folder}: {WEIGHTS} holds other tensors than its {MANIFEST}'s config declares")
    if not all(np.isfinite(a).all() for a in arrays.values()) or not np.all(arrays["input_scale"] != 0):
        raise ModelFileError(f"{folder}: {WEIGHTS} holds NaN or infinite weights, or a zero input scale")
    net.load_state_dict({k: torch.from_numpy(v) for k, v in arrays.items() if not k.startswith("input_")})
    net.eval()
    return GRUModel(net, arrays["input_mean"], arrays["input_scale"], config, manifest.get("train_config"))

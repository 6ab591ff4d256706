"""gridnav episodes as Minari datasets (Farama's offline-RL format, arrow backend), and back.

:func:`record` drives a policy step by step in a gridnav Gymnasium environment and yields its
episodes: the observations exactly as the environment gives them, the actions, rewards,
terminations and truncations, and one info per observation (the environment's own:
``is_success``, ``collision``, ``optimal_actions``, the bitmask of the optimal moves at the
agent's cell, ``sim_time`` in physics; plus ``cell``, the agent's (x, y) cell, and
``position``, its centre in world units). Episode i resets with :func:`episode_seed` of the
export's seed, so the same seed and settings give the same episodes.

:func:`export` writes them as a Minari dataset with the arrow backend: one folder per episode,
written as the episode ends (memory holds one episode), in a hidden staging folder beside the
dataset that replaces it only when the last episode is written (an interrupted export leaves
no dataset). Its metadata holds the environment's spec (so ``recover_environment()`` rebuilds
it), the evaluation spec, author, description, algorithm and Minari version. The folder is
Minari's own: ``$MINARI_DATASETS_PATH/<dataset id>``, else ``~/.minari/datasets/<dataset id>``.

:func:`load` reads one back, checked (a folder that lost a file, a truncated arrow file, an
edited ``metadata.json`` are a DatasetError), and :func:`to_table` turns a dataset of
``gridnav/GridNav-v0`` into the table ``gridnav generate`` makes (:mod:`gridnav.columns`): one
row per step, the observation's columns mapped back to sensor_i, distance_to_goal and
goal_direction, the action and the optimal-move mask from the infos.

Minari is imported inside the functions that use it (``pip install "minari[arrow]>=0.5,<0.6"``).
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import numpy as np
import pandas as pd
from gymnasium import spaces

from ._version import __version__
from .columns import dtypes
from .envs import CONTINUOUS_ENV_ID, GRID_ENV_ID, PHYSICS_ENV_ID
from .envs.config import GridNavConfig
from .errors import ConfigError, DatasetError, GridnavError
from .files import atomic_folder
from .interrupts import check as check_interrupt
from .sensors import goal_features, grid_sensors, sensor_columns
from .streams import MINARI_STREAM
from .validate import MAX_RUNS, check_int, check_seed

ENV_IDS = (GRID_ENV_ID, PHYSICS_ENV_ID, CONTINUOUS_ENV_ID)
"""The environments a policy can be recorded in."""
TABLE_FEATURES = ("dist+dir", "dist+dir-sincos")
"""The GridNav-v0 observations :func:`to_table` maps back to dataset columns (both hold the goal
bearing; ``dist`` and ``patch`` do not)."""
READ_CHUNK = 500
"""Episodes :func:`to_table` asks Minari for at once (its reader's cost grows faster than the
episodes it opens together)."""
MINARI_HINT = 'needs Minari with its arrow backend: pip install "minari[arrow]>=0.5,<0.6"'
ID_RULE = "a Minari dataset id, (namespace/)name-vN such as gridnav/GridNav-expert-v0"
_ID = re.compile(r"^(?:[-_\w][-_\w/]*[-_\w]+/)?[-_\w]+?-v\d+$")  # Minari's DATASET_ID_RE, version required


def _minari():
    """The minari package, with its arrow storage; DatasetError with the install hint if missing."""
    try:
        import minari
        import minari.dataset._storages.arrow_storage  # noqa: F401 (needs pyarrow)
    except ImportError as exc:
        raise DatasetError(f"minari: {MINARI_HINT} ({exc})") from None
    return minari


def check_dataset_id(name, field: str = "dataset_id") -> str:
    """``name`` if Minari takes it as a dataset id with a version (``(namespace/)name-vN``);
    ConfigError otherwise (Minari refuses a space, and a missing version breaks its parser)."""
    if not isinstance(name, str) or not _ID.fullmatch(name) or "//" in name:
        raise ConfigError(field, name, ID_RULE)
    return name


def datasets_root(root=None) -> Path:
    """The folder of Minari datasets: ``root`` if given, else ``$MINARI_DATASETS_PATH``, else
    ``~/.minari/datasets`` (Minari's own rule; nothing is created)."""
    if root is not None:
        return Path(root)
    env = os.environ.get("MINARI_DATASETS_PATH")
    return Path(env) if env else Path.home() / ".minari" / "datasets"


def dataset_path(name: str, root=None) -> Path:
    """The folder of dataset ``name`` (its ``data/`` inside) under :func:`datasets_root`."""
    return datasets_root(root) / check_dataset_id(name)


def episode_seed(seed: int, i: int) -> int:
    """The reset seed of episode ``i`` of an export seeded ``seed``: 63 bits of
    ``SeedSequence(seed, spawn_key=(MINARI_STREAM, i))``."""
    state = np.random.SeedSequence(check_seed("seed", seed), spawn_key=(MINARI_STREAM, check_int("i", i, 0)))
    return int(state.generate_state(1, np.uint64)[0] >> np.uint64(1))


# ----------------------------------------------------------------------------- recording

@dataclass(frozen=True)
class Recorded:
    """One episode of ``n`` steps as Minari stores it."""

    seed: int
    """The seed its ``reset`` was given."""
    observations: np.ndarray
    """(n + 1, D): the reset observation, then one per step, as the environment gave them."""
    actions: np.ndarray
    """(n,) moves (int64) or (n, 2) velocity commands (the action space's dtype)."""
    rewards: np.ndarray
    """(n,) float64."""
    terminations: np.ndarray
    """(n,) bool."""
    truncations: np.ndarray
    """(n,) bool."""
    infos: dict
    """Key -> n + 1 values, one per observation (lists of scalars, or (n + 1, k) arrays)."""


def _grid_config(env) -> GridNavConfig:
    """The GridNavConfig of a gridnav environment (a physics env's ``config.grid``)."""
    cfg = env.config
    return getattr(cfg, "grid", cfg)


def check_env(env):
    """``env`` (made by ``gymnasium.make``) if it is a gridnav environment; its unwrapped env."""
    spec = getattr(env, "spec", None)
    if spec is None or spec.id not in ENV_IDS:
        raise ConfigError("env", getattr(spec, "id", type(env).__name__), "a gridnav environment made by "
                          "gymnasium.make: " + ", ".join(ENV_IDS))
    return env.unwrapped


def _policy_obs(env, rays: int) -> dict:
    """What :func:`gridnav.evaluate.run_episodes` shows a policy, for the env's agent: its
    sensor readings (the physics env's own, else the grid's), the goal features of its cell
    (float64) and the cell."""
    cx, cy = (int(v) for v in env.cell)
    gx, gy = env.world.goal
    distance, direction = goal_features(cx, cy, gx, gy)
    readings = getattr(env, "readings", None)
    if readings is None:
        readings = grid_sensors(env.world.occupancy, [(cx, cy)], rays)[0]
    obs = {f"sensor_{i}": np.asarray(readings[i:i + 1]) for i in range(rays)}
    obs.update(distance_to_goal=np.atleast_1d(distance), goal_direction=np.atleast_1d(direction),
               cell_x=np.array([cx]), cell_y=np.array([cy]))
    return obs


def _info(info: dict, env) -> dict:
    return {**info, "cell": np.array(env.cell, dtype=np.int64), "position": np.array(env.position, dtype=np.float64)}


def _stack(infos: list[dict]) -> dict:
    """Per-step info dicts -> key -> the n + 1 values (arrays for vectors, lists for scalars)."""
    out = {}
    for key in infos[0]:
        values = [d[key] for d in infos]
        out[key] = np.stack(values) if isinstance(values[0], np.ndarray) else np.asarray(values).tolist()
    return out


def record(env, policy, episodes: int, seed: int = 0) -> Iterator[Recorded]:
    """Episodes of ``policy`` (a :class:`gridnav.policy.Policy`; a velocity-command one, such as
    physics.ExpertDrive, in ``gridnav/PhysicsNavContinuous-v0``) in ``env``, each reset with
    :func:`episode_seed` ``(seed, i)`` and run until the env terminates or truncates it. The
    policy is reset on each episode's world (``first_index`` i) and asked one move per step.
    The arguments are checked at the call, the episodes made as they are taken."""
    base, continuous = check_env(env), check_policy(env, policy)
    episodes, seed = check_int("episodes", episodes, 1, MAX_RUNS), check_seed("seed", seed)
    return (_episode(env, base, policy, continuous, episode_seed(seed, i), i) for i in range(episodes))


def check_policy(env, policy) -> bool:
    """Whether ``policy`` gives velocity commands; ConfigError unless that is what ``env``
    takes (a Box action space) and it has the Policy methods it needs."""
    continuous = getattr(policy, "continuous", False) is True
    name = getattr(policy, "name", type(policy).__name__)
    if continuous != isinstance(env.action_space, spaces.Box):
        want = "a policy of the 8 moves" if continuous else "a velocity-command policy"
        raise ConfigError("policy", name, f"{want} in {env.spec.id}")
    if not all(callable(getattr(policy, m, None)) for m in ("reset", "command" if continuous else "act")):
        raise ConfigError("policy", name, "a gridnav.policy.Policy")
    return continuous


def _episode(env, base, policy, continuous: bool, seed: int, i: int) -> Recorded:
    check_interrupt()
    cfg = _grid_config(base)
    row = np.zeros(1, dtype=np.int64)
    obs, info = env.reset(seed=seed)
    policy.reset([base.world], cfg.diagonal, i)
    observations, infos, actions, rewards, ends = [obs], [_info(info, base)], [], [], []
    while True:
        if continuous:
            cmd = policy.command(np.asarray(obs)[None], row, np.array([base.position], dtype=np.float64))
            a = np.asarray(cmd, dtype=env.action_space.dtype).reshape(env.action_space.shape)
        else:
            a = np.int64(np.asarray(policy.act(_policy_obs(base, cfg.rays), row))[0])
        obs, reward, terminated, truncated, info = env.step(a)
        observations.append(obs)
        infos.append(_info(info, base))
        actions.append(a)
        rewards.append(float(reward))
        ends.append((bool(terminated), bool(truncated)))
        if terminated or truncated:
            break
    end = np.array(ends, dtype=bool).reshape(-1, 2)
    return Recorded(seed, np.stack(observations), np.stack(actions) if continuous else np.array(actions, np.int64),
                    np.array(rewards, dtype=np.float64), end[:, 0].copy(), end[:, 1].copy(), _stack(infos))


# ----------------------------------------------------------------------------- writing

def _write_episode(data: Path, k: int, ep: Recorded, obs_space, act_space) -> int:
    """Episode ``k`` into ``data/k/`` in the layout of Minari's ArrowStorage (``part-0.arrow``
    and ``metadata.json``, the columns encoded by Minari's own encoders); its step count.
    (ArrowStorage.update_episodes rescans the whole dataset for its size after every episode,
    so writing through it takes time quadratic in the episodes.)"""
    import pyarrow as pa
    from minari.dataset._storages.arrow_storage import _encode_info, _encode_space

    n = len(ep.rewards)
    batch = pa.RecordBatch.from_pydict({
        "observations": _encode_space(obs_space, ep.observations, jpeg_encoding=False),
        "actions": _encode_space(act_space, ep.actions, pad=1, jpeg_encoding=False),
        "rewards": np.pad(ep.rewards, (0, 1)), "terminations": np.pad(ep.terminations, (0, 1)),
        "truncations": np.pad(ep.truncations, (0, 1)), "infos": _encode_info(ep.infos)})
    folder = data / str(k)
    folder.mkdir()
    with pa.OSFile(str(folder / "part-0.arrow"), "wb") as sink, pa.ipc.new_file(sink, batch.schema) as writer:
        writer.write_batch(batch)
    r = ep.rewards
    meta = {"id": k, "total_steps": n, "seed": ep.seed, "rewards_sum": float(r.sum()), "rewards_mean": float(r.mean()),
            "rewards_std": float(r.std()), "rewards_max": float(r.max()), "rewards_min": float(r.min())}
    (folder / "metadata.json").write_text(json.dumps(meta))
    return n


def _size_mb(folder: Path) -> float:
    """Minari's ``dataset_size``: the sizes of everything under ``folder`` in MB, to 0.1 (its
    ``get_size``, without holding every path: 200 MB of them for 100,000 episodes)."""
    total, stack = 0, [str(folder)]
    while stack:
        with os.scandir(stack.pop()) as entries:
            for e in entries:
                total += e.stat(follow_symlinks=False).st_size
                if e.is_dir(follow_symlinks=False):
                    stack.append(e.path)
    return float(np.round(total / 1e6, 1))


def _spec_json(env) -> str:
    try:
        return env.spec.to_json()
    except (TypeError, ValueError) as exc:
        raise ConfigError("env", env.spec.id, f"an environment whose spec is JSON (its kwargs: {exc})") from None


def export(name: str, env, policy, episodes: int, seed: int = 0, root=None, replace: bool = False,
           progress: Callable[[int, int], None] | None = None, author: str = "gridnav",
           description: str | None = None, algorithm_name: str | None = None,
           code_permalink: str | None = None) -> tuple[Path, int]:
    """Record ``episodes`` episodes of ``policy`` in ``env`` (:func:`record`) as the Minari
    dataset ``name`` under :func:`datasets_root` ``(root)``; (its folder, total steps). A dataset
    already there is a DatasetError unless ``replace`` (then replaced whole, at the end)."""
    minari = _minari()
    from minari.dataset.minari_storage import MinariStorage

    folder = dataset_path(name, root)
    check_env(env)
    spec = _spec_json(env)
    if folder.exists() and any(folder.iterdir()) and not replace:
        raise DatasetError(f"minari:{name}: a dataset is already at {str(folder)!r}; give another name or version")
    episodes_made = record(env, policy, episodes, seed)  # checks the policy against the env now
    steps = 0
    with atomic_folder(folder) as stage:
        storage = MinariStorage.new(stage / "data", observation_space=env.observation_space,
                                    action_space=env.action_space, env_spec=env.spec, data_format="arrow",
                                    jpeg_encoding=False)
        for k, ep in enumerate(episodes_made):
            steps += _write_episode(storage.data_path, k, ep, env.observation_space, env.action_space)
            if progress is not None:
                progress(k + 1, episodes)
        meta = {"dataset_id": name, "author": {author}, "algorithm_name": algorithm_name or f"gridnav {policy.name}",
                "description": description or f"{episodes} episodes of gridnav's {policy.name} policy in {env.spec.id}",
                "minari_version": minari.__version__, "eval_env_spec": spec, "total_episodes": episodes,
                "total_steps": steps, "gridnav": {"version": __version__, "seed": seed, "policy": policy.name}}
        if code_permalink is not None:
            meta["code_permalink"] = code_permalink
        storage.update_metadata(meta)
        storage.update_metadata({"dataset_size": _size_mb(storage.data_path)})
    return folder, steps


# ----------------------------------------------------------------------------- reading

def _why(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0][:200]}" if text else type(exc).__name__


def _arrow_rows(path: Path) -> int | None:
    """The rows of an arrow (IPC) file; None if it is not a whole one (a truncated file has
    lost its footer)."""
    import pyarrow as pa

    try:
        with pa.memory_map(str(path)) as source:
            reader = pa.ipc.open_file(source)
            return sum(reader.get_batch(b).num_rows for b in range(reader.num_record_batches))
    except (pa.ArrowException, OSError):
        return None


def _check_layout(data: Path, where: str) -> None:
    """DatasetError unless ``data`` holds metadata.json and exactly the episode folders 0..N-1
    its metadata counts, each with its metadata.json and arrow file, their steps summing to its
    total_steps."""
    meta = json.loads((data / "metadata.json").read_text())
    if not isinstance(meta, dict) or meta.get("data_format") != "arrow":
        fmt = meta.get("data_format") if isinstance(meta, dict) else None
        raise DatasetError(f"{where}: its data format is {fmt!r}; gridnav reads Minari's arrow datasets")
    n, total = meta.get("total_episodes"), meta.get("total_steps")
    if not isinstance(n, int) or not isinstance(total, int) or n < 0 or total < 0:
        raise DatasetError(f"{where}: its metadata.json has no valid total_episodes / total_steps")
    found = {e.name for e in os.scandir(data) if e.is_dir()}
    if len(found) != n:
        raise DatasetError(f"{where}: it holds {len(found)} episode folders, its metadata.json counts {n}")
    missing = next((str(i) for i in range(n) if str(i) not in found), None)
    if missing is not None:
        raise DatasetError(f"{where}: it lacks the folder of episode {missing}")
    steps = 0
    for i in range(n):
        ep = data / str(i)
        if not (ep / "part-0.arrow").is_file() or not (ep / "metadata.json").is_file():
            raise DatasetError(f"{where}: episode {i} lacks its part-0.arrow or metadata.json")
        count = json.loads((ep / "metadata.json").read_text()).get("total_steps")
        if not isinstance(count, int) or count < 0:
            raise DatasetError(f"{where}: episode {i}'s metadata.json has no valid total_steps")
        if _arrow_rows(ep / "part-0.arrow") != count + 1:
            raise DatasetError(f"{where}: episode {i}'s part-0.arrow does not hold the {count + 1} rows of its "
                               f"{count} steps")
        steps += count
    if steps != total:
        raise DatasetError(f"{where}: its episodes hold {steps} steps, its metadata.json says {total}")


def load(name: str, root=None):
    """The Minari dataset ``name`` under :func:`datasets_root` ``(root)`` (a
    ``minari.MinariDataset``, as ``minari.load_dataset`` gives), its files checked; DatasetError
    naming the dataset and the problem otherwise."""
    minari = _minari()
    where = f"minari:{name}"
    data = dataset_path(name, root) / "data"
    if not data.is_dir():
        raise DatasetError(f"{where}: no Minari dataset at {str(data.parent)!r} (the folder is $MINARI_DATASETS_PATH/"
                           "<name>, else ~/.minari/datasets/<name>)")
    if not (data / "metadata.json").is_file():
        raise DatasetError(f"{where}: {str(data / 'metadata.json')!r} is missing")
    try:
        _check_layout(data, where)
        dataset = minari.MinariDataset(data)
    except GridnavError:
        raise
    except Exception as exc:  # Minari's and pyarrow's errors on a damaged folder: one line
        raise DatasetError(f"{where}: not a readable Minari dataset ({_why(exc)})") from None
    if dataset.id != name:
        raise DatasetError(f"{where}: its metadata.json names it {dataset.id!r}")
    return dataset


def _table_config(dataset, where: str) -> GridNavConfig:
    """The GridNavConfig of a dataset :func:`to_table` can map, from its env spec."""
    spec = dataset.env_spec
    if spec is None or spec.id != GRID_ENV_ID:
        what = "records no environment" if spec is None else f"is a dataset of {spec.id!r}"
        why = {PHYSICS_ENV_ID: " (physics readings, not grid sensor counts)",
               CONTINUOUS_ENV_ID: " (velocity commands, not the 8 moves)"}.get(getattr(spec, "id", None), "")
        raise DatasetError(f"{where}: {what}{why}; a gridnav table needs a dataset of {GRID_ENV_ID}")
    try:
        cfg = GridNavConfig.from_kwargs(dict(spec.kwargs))
    except GridnavError as exc:
        raise DatasetError(f"{where}: its env spec's kwargs are not GridNav-v0's ({exc})") from None
    if cfg.features not in TABLE_FEATURES:
        raise DatasetError(f"{where}: its observations are {cfg.features!r}; dataset columns need the goal bearing "
                           f"({' or '.join(TABLE_FEATURES)})")
    obs, act = dataset.observation_space, dataset.action_space
    if not isinstance(obs, spaces.Box) or obs.shape != (cfg.obs_size,) or act != spaces.Discrete(8):
        brief = lambda sp: f"Box{sp.shape}" if isinstance(sp, spaces.Box) else " ".join(str(sp).split())[:60]  # noqa
        raise DatasetError(f"{where}: its spaces ({brief(obs)}, {brief(act)}) are not those of {GRID_ENV_ID} with its "
                           f"kwargs (Box({cfg.obs_size},), Discrete(8))")
    return cfg


def _episode_rows(ep, k: int, cfg: GridNavConfig, where: str) -> dict:
    """The dataset rows of episode ``k`` (one per step) as columns; DatasetError if it is not
    one a GridNav-v0 env could have given."""
    rays, (h, w) = cfg.rays, cfg.shape
    obs, actions, infos = np.asarray(ep.observations, dtype=np.float64), np.asarray(ep.actions), ep.infos
    n = len(actions)
    bad = lambda what: DatasetError(f"{where}: episode {k}: {what}")  # noqa: E731
    moves = actions.dtype.kind in "iu" and (n == 0 or 0 <= actions.min() <= actions.max() <= 7)
    if obs.shape != (n + 1, cfg.obs_size) or not moves:
        raise bad(f"observations {obs.shape} or actions {actions.shape} are not those of {n} steps of {GRID_ENV_ID}")
    for key, shape in (("cell", (n + 1, 2)), ("optimal_actions", (n + 1,))):
        if key not in infos or np.shape(infos[key]) != shape:
            raise bad(f"its infos lack {key!r} for every observation (record with `gridnav minari`)")
    cells, masks = np.asarray(infos["cell"])[:n], np.asarray(infos["optimal_actions"])[:n]
    if cells.dtype.kind not in "iu" or (n and (cells.min() < 0 or cells[:, 0].max() >= w or cells[:, 1].max() >= h)):
        raise bad(f"a cell lies outside the {w}x{h} grid")
    if masks.dtype.kind not in "iu" or (n and not 0 <= masks.min() <= masks.max() <= 255):
        raise bad("optimal_actions holds a value outside [0, 255]")
    d = obs[:n, rays]
    sin, cos = (np.sin(obs[:n, rays + 1]), np.cos(obs[:n, rays + 1])) if cfg.features == "dist+dir" \
        else (obs[:n, rays + 1], obs[:n, rays + 2])
    goal = cells + np.rint(np.column_stack([d * sin, d * cos])).astype(np.int64)  # float32 is far within half a cell
    distance, direction = goal_features(cells[:, 0], cells[:, 1], goal[:, 0], goal[:, 1])
    if n and ((goal != goal[0]).any() or np.abs(distance - d).max() > 1e-4 * max(1.0, float(d.max()))):
        raise bad("its observations do not point to one goal from the recorded cells")
    sensors = obs[:n, :rays]
    if rays == 8 and (sensors != np.rint(sensors)).any():
        raise bad("an 8-ray reading is not a whole count of cells")
    cols = {"run_id": np.full(n, k), "position_x": cells[:, 0], "position_y": cells[:, 1]}
    cols.update({c: sensors[:, i] for i, c in enumerate(sensor_columns(rays))})
    cols.update(distance_to_goal=distance, goal_direction=direction, action=actions, optimal_actions=masks)
    return cols


def to_table(dataset) -> pd.DataFrame:
    """The rows of a Minari dataset of ``gridnav/GridNav-v0`` (observations ``dist+dir`` or
    ``dist+dir-sincos``, infos with ``cell`` and ``optimal_actions``, as :func:`export`
    writes) in the columns and dtypes of :mod:`gridnav.columns`: one row per step, run_id the
    episode's position in the dataset, timestamp the row's. The goal features are recomputed
    from the cell and the goal the float32 observation points to, so they are the bits
    ``gridnav generate`` gives; 16- and 32-ray readings keep the observation's float32 values.
    A non-expert policy's rows may hold a move outside ``optimal_actions``. DatasetError for a
    dataset of another environment, or whose episodes do not read back whole."""
    where = f"minari:{getattr(dataset, 'id', '?')}"
    cfg = _table_config(dataset, where)
    types = {c: t for c, t in dtypes(cfg.rays).items() if c != "timestamp"}
    chunks, ids, done = [], dataset.episode_indices, 0
    try:
        for lo in range(0, len(ids), READ_CHUNK):  # Minari opens the arrow files of one call together
            rows = []
            for ep in dataset.iterate_episodes(ids[lo:lo + READ_CHUNK]):
                check_interrupt()
                rows.append(_episode_rows(ep, done + len(rows), cfg, where))
            done += len(rows)
            chunks.append({c: np.concatenate([r[c] for r in rows]).astype(t) for c, t in types.items()} if rows else {})
    except GridnavError:
        raise
    except Exception as exc:  # a damaged arrow file, read by pyarrow
        raise DatasetError(f"{where}: an episode does not read back ({_why(exc)})") from None
    if done != dataset.total_episodes:
        raise DatasetError(f"{where}: {done} episodes read back of the {dataset.total_episodes} it counts")
    chunks = [c for c in chunks if c]
    cols = {c: np.concatenate([k[c] for k in chunks]) if chunks else np.zeros(0, t) for c, t in types.items()}
    df = pd.DataFrame({"timestamp": np.arange(len(cols["run_id"]), dtype=np.int64), **cols})
    df.attrs["minari"] = {"dataset_id": dataset.id, "env_id": GRID_ENV_ID, "env_kwargs": dict(dataset.env_spec.kwargs)}
    return df

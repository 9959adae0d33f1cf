"""rl-baselines3-zoo run folders: finding an agent zip as rl-zoo's ``enjoy`` does, and what the run recorded.

rl-zoo's ``train`` writes, for ``--algo ALGO --env ENV_ID`` (ENV = the id with ``/``
replaced by ``-``, rl-zoo's ``EnvironmentName``)::

    LOGS/ALGO/ENV_N/ENV.zip                  the final model (N: 1 + the latest id so far)
    LOGS/ALGO/ENV_N/best_model.zip           with evaluation
    LOGS/ALGO/ENV_N/rl_model_STEPS_steps.zip checkpoints (--save-freq)
    LOGS/ALGO/ENV_N/ENV/config.yml, args.yml, command.txt, vecnormalize.pkl (with normalize)

``enjoy -f LOGS --algo ALGO --env ENV_ID [--exp-id N] [--load-best]`` resolves the zip
with the rules ``resolve_run_zip`` follows, and reads the statistics from the ``ENV/``
folder. That folder is named after the env, not the run, so it is found again when
the run folder was renamed (``run_params``).

rl-zoo writes its YAML files with ``yaml.dump`` of ``OrderedDict`` objects (python
tags) and reads them with PyYAML's unsafe loader. certify reads them with
``read_zoo_yaml``, a small parser of that layout that only ever produces strings,
numbers, booleans, None and one level of nested mappings: nothing in the file is
executed, and PyYAML is not needed.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from certify.agents.errors import RunFolderError


def env_folder_name(env_id: str) -> str:
    """The file-system name rl-zoo gives an env id (``certify/Parking-v0`` -> ``certify-Parking-v0``)."""
    return str(env_id).replace("/", "-")


# --- rl-zoo's YAML files -------------------------------------------------------------------------
_ORDERED_DICT_TAG = "!!python/object/apply:collections.OrderedDict"


def _scalar(text: str) -> Any:
    """A YAML scalar as ``yaml.dump`` writes it; anything else (flow lists, python tags) stays the raw string."""
    t = text.strip()
    if t in ("", "null", "~", "Null", "NULL"):
        return None
    if t in ("true", "True", "TRUE"):
        return True
    if t in ("false", "False", "FALSE"):
        return False
    if len(t) >= 2 and t[0] == t[-1] == "'":
        return t[1:-1].replace("''", "'")
    if len(t) >= 2 and t[0] == t[-1] == '"':
        return t[1:-1].replace('\\"', '"')
    for kind in (int, float):
        try:
            return kind(t)
        except ValueError:
            pass
    return t


_MAPPING_ENTRY = re.compile(r"^([A-Za-z_][\w.\-]*|'[^']*'): ?(.*)$")


def _value(first: str, rest: list[str]) -> Any:
    """A value whose first line is ``first`` and whose continuation lines (dedented) are ``rest``.

    ``key: value`` lines make a mapping (one level: deeper entries are dropped; yaml.dump
    quotes any scalar string holding ": "); a list or other block stays its raw text.
    """
    lines = [first, *rest]
    if _MAPPING_ENTRY.match(first.strip()) and not first.lstrip().startswith(("'", '"')):
        return {str(_scalar(m.group(1))): _scalar(m.group(2)) for line in lines if not line.startswith(" ")
                for m in [_MAPPING_ENTRY.match(line)] if m is not None}
    return _scalar(first) if not rest else " ".join(line.strip() for line in lines)


def read_zoo_yaml(path: str | Path) -> dict[str, Any]:
    """The top-level entries of an rl-zoo ``config.yml`` / ``args.yml`` (see the module docstring).

    Both the ``OrderedDict`` form rl-zoo writes and a plain ``key: value`` mapping are read;
    an unreadable file gives an empty dict (the files are hints, never required).
    """
    try:
        lines = [ln.rstrip("\n") for ln in Path(path).read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return {}
    if not lines:
        return {}
    entries: list[tuple[str, str, list[str]]] = []  # (key, first value line, continuation lines)
    if lines[0].strip() == _ORDERED_DICT_TAG:
        # "- - - key" (first) / "  - - key", then "    - value", continuations indented by 6
        key: str | None = None
        for line in lines[1:]:
            m = re.match(r"^(?:- |  )- - (.*)$", line)
            if m is not None:
                key = str(_scalar(m.group(1)))
                continue
            if key is not None and line.startswith("    - ") and (not entries or entries[-1][0] != key):
                entries.append((key, line[6:], []))
            elif entries and line.startswith("      "):
                entries[-1][2].append(line[6:])
    else:
        for line in lines:
            m = _MAPPING_ENTRY.match(line)
            if m is not None and not line.startswith(" "):
                entries.append((str(_scalar(m.group(1))), m.group(2), []))
            elif entries and line.startswith("  "):
                entries[-1][2].append(line[2:])
    out: dict[str, Any] = {}
    for key, first, rest in entries:
        if not first.strip() and rest:  # "key:" followed by an indented block
            first, rest = rest[0], rest[1:]
        out[key] = _value(first, rest)
    return out


def normalizes_observations(setting: Any) -> bool:
    """Whether rl-zoo's ``normalize`` hyperparameter (bool, "dict(...)" string or mapping) normalizes observations."""
    if setting is None or setting is False:
        return False
    if isinstance(setting, dict):
        return bool(setting.get("norm_obs", True))
    if isinstance(setting, str):
        compact = setting.replace(" ", "")
        return setting.strip().lower() not in ("false", "") and \
            "norm_obs=False" not in compact and "'norm_obs':False" not in compact
    return bool(setting)


# --- the env-id folder of a run --------------------------------------------------------------------
@dataclass(frozen=True)
class ZooParams:
    """What an rl-zoo run folder recorded next to an agent zip.

    Attributes:
        folder: the ``ENV/`` folder (holding config.yml, args.yml, vecnormalize.pkl).
        env_id: the gymnasium id rl-zoo trained on (args.yml ``env``), if recorded.
        algo: the algorithm (args.yml ``algo``), if recorded.
        normalize: whether config.yml asks for observation normalization (None: no config.yml).
        vecnormalize: the statistics file, if present.
    """

    folder: Path
    env_id: str | None
    algo: str | None
    normalize: bool | None
    vecnormalize: Path | None


def _params_folder(zip_path: Path, env_id: str | None) -> Path | None:
    run = zip_path.parent
    names = [env_folder_name(env_id)] if env_id else []
    # the final model is named after the env; a run folder not renamed is ENV_N
    names += [zip_path.stem, re.sub(r"_\d+$", "", run.name)]
    for name in names:
        if (run / name).is_dir() and any((run / name / f).is_file()
                                         for f in ("config.yml", "args.yml", "vecnormalize.pkl")):
            return run / name
    # a renamed run folder and a best_model/checkpoint zip: the one env-id folder rl-zoo wrote
    found = [d for d in sorted(run.iterdir()) if d.is_dir() and
             ((d / "args.yml").is_file() or (d / "config.yml").is_file())] if run.is_dir() else []
    return found[0] if len(found) == 1 else None


def run_params(zip_path: str | Path, env_id: str | None = None) -> ZooParams | None:
    """The rl-zoo ``ENV/`` folder belonging to ``zip_path`` and what it records; None if there is none.

    Looked for beside the zip: ``env_folder_name(env_id)`` when the env is known, the zip's
    stem, the run folder's name without its ``_N``, and else the single sub-folder holding
    ``args.yml`` or ``config.yml`` (a renamed run folder).
    """
    folder = _params_folder(Path(zip_path), env_id)
    if folder is None:
        return None
    args = read_zoo_yaml(folder / "args.yml")
    config = read_zoo_yaml(folder / "config.yml") if (folder / "config.yml").is_file() else None
    vec = folder / "vecnormalize.pkl"
    recorded = args.get("env")
    return ZooParams(folder=folder, env_id=str(recorded) if recorded else None,
                     algo=str(args["algo"]) if args.get("algo") else None,
                     normalize=None if config is None else normalizes_observations(config.get("normalize")),
                     vecnormalize=vec if vec.is_file() else None)


# --- resolving -f LOGS --algo ALGO --env ENV [--exp-id N] [--load-best] ------------------------------------
def latest_run_id(algo_folder: Path, env_name: str) -> int:
    """The greatest N of the ``{env_name}_N`` folders in ``algo_folder`` (0 if none), as rl-zoo counts."""
    ids = [int(m.group(1)) for d in algo_folder.glob(f"{env_name}_*")
           for m in [re.fullmatch(re.escape(env_name) + r"_(\d+)", d.name)] if m and d.is_dir()]
    return max(ids, default=0)


def _checkpoint_steps(path: Path) -> int | None:
    m = re.fullmatch(r"rl_model_(\d+)_steps\.zip", path.name)
    return int(m.group(1)) if m else None


def _env_id_of(env: str) -> str:
    """A gymnasium id for ``env``: a certify short name (``parking``) becomes its model's id."""
    if "/" not in env and "-v" not in env:
        from certify.envs import env_names, make_model

        if env.lower() in env_names():
            return make_model(env.lower()).env_id
    return env


def resolve_run_zip(folder: str | Path, algo: str, env: str, exp_id: int = 0, load_best: bool = False,
                    load_checkpoint: int | None = None, load_last_checkpoint: bool = False) -> Path:
    """The agent zip rl-zoo's ``enjoy -f folder --algo algo --env env ...`` would load.

    Args:
        folder: the log folder (``-f``, rl-zoo's ``logs/``).
        algo: the algorithm's rl-zoo name (``ppo``, ``sac``, ...): the sub-folder ``folder/algo``.
        env: the gymnasium id (``certify/Parking-v0``) or certify's short name (``parking``).
        exp_id: the run ``{env}_{exp_id}``; 0 means the latest; negative means no run folder
            (zips directly in ``folder/algo``, as rl-zoo's ``--exp-id -1``).
        load_best: ``best_model.zip`` instead of the final ``{env}.zip``.
        load_checkpoint: the checkpoint ``rl_model_{N}_steps.zip``.
        load_last_checkpoint: the checkpoint with the most steps.

    Raises:
        RunFolderError: one line naming what is missing (folder, run, file) or the conflicting options.
    """
    chosen = [name for name, on in (("--load-best", load_best), ("--load-checkpoint", load_checkpoint is not None),
                                    ("--load-last-checkpoint", load_last_checkpoint)) if on]
    if len(chosen) > 1:
        raise RunFolderError(f"{' and '.join(chosen)} name different zips of a run: give one of them")
    root = Path(folder)
    if not root.is_dir():
        raise RunFolderError(f"{root}: no such log folder")
    algo_folder = root / algo
    if not algo_folder.is_dir():
        present = sorted(d.name for d in root.iterdir() if d.is_dir())
        raise RunFolderError(f"{algo_folder}: no such folder (algorithms in {root}: {', '.join(present) or 'none'})")
    name = env_folder_name(_env_id_of(env))
    runs = sorted((d.name for d in algo_folder.iterdir() if d.is_dir() and re.fullmatch(re.escape(name) + r"_\d+",
                                                                                       d.name)),
                  key=lambda n: int(n.rpartition("_")[2]))
    if exp_id == 0:
        exp_id = latest_run_id(algo_folder, name)
        if exp_id == 0:
            there = ", ".join(sorted(d.name for d in algo_folder.iterdir())) or "none"
            raise RunFolderError(f"{algo_folder}: no run folder {name}_N for env {env} (folders there: {there})")
    run = algo_folder / f"{name}_{exp_id}" if exp_id > 0 else algo_folder
    if not run.is_dir():
        raise RunFolderError(f"{run}: no such run folder (runs of {env} there: {', '.join(runs) or 'none'})")
    if load_best:
        path = run / "best_model.zip"
    elif load_checkpoint is not None:
        path = run / f"rl_model_{int(load_checkpoint)}_steps.zip"
    elif load_last_checkpoint:
        checkpoints = [(s, p) for p in run.glob("rl_model_*_steps.zip")
                       for s in [_checkpoint_steps(p)] if s is not None]
        if not checkpoints:
            raise RunFolderError(f"{run}: no checkpoint rl_model_N_steps.zip (train with --save-freq)")
        path = max(checkpoints)[1]
    else:
        path = run / f"{name}.zip"
    if not path.is_file():
        zips = sorted(p.name for p in run.glob("*.zip"))
        raise RunFolderError(f"{path}: no such agent zip (zips in {run}: {', '.join(zips) or 'none'})")
    return path

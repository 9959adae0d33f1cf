"""The evaluation pipeline: oracle-trained (default) and agent-trained certificates, and checking agents.

- ``oracle_certificate``: plans oracle trajectories on the family's training tasks,
  trains the default certificate on them and caches it (with the oracle set)
  under the user's cache folder, keyed by the sha256 of everything it depends on
  (env parameters, planner and its settings, seeds, certificate kind, training
  config, certify's version). ``certify check --agent`` without ``--certificate``
  uses it.
- ``agent_certificate``: the paper's "RL-trained" certificate: trained on the
  agent's own trajectories of the training tasks that solve their task.
- ``evaluate``: roll an agent out on tasks and check its trajectories.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from certify.envs.base import EnvModel
from certify.errors import CertifyError
from certify.trajectories import TrajectorySet


def cache_root() -> Path:
    """Where cached certificates live: $CERTIFY_CACHE, else $XDG_CACHE_HOME/certify, else ~/.cache/certify."""
    if os.environ.get("CERTIFY_CACHE"):
        return Path(os.environ["CERTIFY_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "certify"


@dataclass(frozen=True)
class OracleCertificateConfig:
    """How the default (oracle-trained) certificate of an environment is made.

    Attributes:
        planner: oracle planner name (``planners.registry``).
        episodes: oracle trajectories per training task.
        seed: seeds the start states, the planner and the certificate's training.
        network: "mlp" or "lstm".
        param: "structured" (default) or "paper".
        training: extra ``TrainingConfig`` fields.
    """

    planner: str = "casadi"
    episodes: int = 4
    seed: int = 0
    network: str = "mlp"
    param: str = "structured"
    training: dict = field(default_factory=dict)

    def key(self, model: EnvModel) -> str:
        from certify import __version__

        blob = json.dumps({"config": asdict(self), "model": model.describe(), "certify": __version__},
                          sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()


@dataclass
class CertificateBundle:
    """A certificate with the file it lives in and the trajectories it was trained on."""

    certificate: Any
    path: Path
    trajectories: TrajectorySet
    cached: bool
    label: str


def oracle_certificate(model: EnvModel, config: OracleCertificateConfig | None = None, use_cache: bool = True,
                       cache_dir: Path | None = None,
                       progress: Callable[[str], None] | None = None) -> CertificateBundle:
    """The environment's default certificate: trained on oracle trajectories of the training tasks (cached)."""
    from certify.certificates import load_certificate, train_certificate
    from planners.registry import get_planner, plan_tasks

    config = config or OracleCertificateConfig()
    folder = Path(cache_dir) if cache_dir is not None else cache_root()
    stem = f"{model.name}-{config.network}-{config.param}-{config.key(model)[:16]}"
    cert_path, oracle_path = folder / f"{stem}.pt", folder / f"{stem}-oracle.npz"
    if use_cache and cert_path.is_file() and oracle_path.is_file():
        return CertificateBundle(load_certificate(cert_path), cert_path, TrajectorySet.load(oracle_path), True,
                                 "oracle-trained")
    family = model.family()
    if progress:
        progress(f"planning oracle trajectories on training tasks {family.train_indices} ({config.planner})")
    planner = get_planner(config.planner, model)
    oracle, results = plan_tasks(planner, model, family.train_indices, episodes=config.episodes, seed=config.seed)
    unsolved = [r for r in results if not r.result.success]
    if unsolved or len(oracle) == 0:
        first = unsolved[0] if unsolved else None
        why = f": task {first.task_index} episode {first.episode}: {first.result.reason}" if first else ""
        raise CertifyError(f"the {config.planner} oracle did not solve every training task{why}")
    if progress:
        progress(f"training the default certificate ({config.network}, {config.param}) on {len(oracle)} "
                 "oracle trajectories")
    cert, _ = train_certificate(oracle, family, model=config.network, param=config.param, seed=config.seed,
                                **config.training)
    folder.mkdir(parents=True, exist_ok=True)
    oracle.save(oracle_path)
    cert.save(cert_path)
    return CertificateBundle(cert, cert_path, oracle, False, "oracle-trained")


def agent_certificate(trajectories: TrajectorySet, model: EnvModel, out_path: Path, network: str = "mlp",
                      param: str = "structured", seed: int = 0) -> CertificateBundle | None:
    """The "RL-trained" certificate of the paper: trained on the agent's solving training-task trajectories.

    Returns None when the agent solved no training trajectory (nothing to train on).
    """
    from certify.certificates import train_certificate

    family = model.family()
    train = trajectories.select((trajectories.task_index < family.n_train) & trajectories.solved)
    if len(train) == 0:
        return None
    cert, _ = train_certificate(train, family, model=network, param=param, seed=seed)
    cert.save(out_path)
    return CertificateBundle(cert, Path(out_path), train, False, "RL-trained")


def solved_all_training(trajectories: TrajectorySet, n_train: int) -> bool | None:
    """Whether every training-task trajectory of the set solved its task (the paper's star when not).

    None when the set holds no training-task trajectory (nothing was tested).
    """
    sel = trajectories.task_index < n_train
    if not sel.any():
        return None
    return bool(trajectories.solved[sel].all())


def safe_name(name: str, taken: set[str]) -> str:
    """A folder name for an agent: its name with path-unsafe characters replaced, unique among ``taken``."""
    base = "".join(c if c.isalnum() or c in "-_." else "-" for c in name).strip("-.") or "agent"
    out, k = base, 2
    while out in taken:
        out, k = f"{base}-{k}", k + 1
    taken.add(out)
    return out


def replace_dir(tmp: Path, final: Path) -> None:
    """Move a finished folder into place (the old one, if any, is replaced only now)."""
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)


def test_tasks(model: EnvModel, tasks: Sequence[int] | None) -> list[int]:
    family = model.family()
    return list(tasks) if tasks is not None else list(range(family.n_tasks))

"""Agents given as Python callables: ``module:function`` or ``path/to/file.py:function``.

The convention: the named object is either

- a **batch policy**, called with observations (n, obs_dim) float32 and returning
  actions (n, action_dim); or
- a **factory**: a callable whose first parameter is named ``model`` (a function
  ``make(model)`` or a class such as ``certify.policies:ParkingPathFollower``).
  It is called once with the environment model and must return a batch policy.

A returned policy whose attribute ``observes_time`` is true is called
``policy(obs, steps)`` with the elapsed step counts (see ``certify.rollout``).
Importing the module runs its code: a callable is trusted by construction.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from certify.agents.sb3 import AgentLoadError
from certify.envs.base import EnvModel


def is_file_target(target: str) -> bool:
    return target.endswith(".py") or "/" in target or "\\" in target


def _import_file(path: Path) -> Any:
    if not path.is_file():
        raise AgentLoadError(f"{path}: no such Python file")
    digest = hashlib.sha256(str(path.resolve()).encode()).hexdigest()[:12]
    name = f"certify_agent_{path.stem}_{digest}"
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise AgentLoadError(f"{path}: cannot be imported as a Python module")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except Exception as e:
        sys.modules.pop(name, None)
        raise AgentLoadError(f"{path}: importing it failed ({type(e).__name__}: {e})") from None
    return module


def resolve(spec: str) -> tuple[Any, Path | None]:
    """The object a ``module:function`` / ``file.py:function`` spec names, and its source file (if known)."""
    target, sep, attr = spec.rpartition(":")
    if not sep or not target or not attr:
        raise AgentLoadError(f"agent {spec!r}: expected module:function or path.py:function")
    if is_file_target(target):
        module = _import_file(Path(target))
    else:
        try:
            module = importlib.import_module(target)
        except ImportError as e:
            raise AgentLoadError(f"agent {spec!r}: cannot import module {target!r} ({e})") from None
        except Exception as e:
            raise AgentLoadError(f"agent {spec!r}: importing {target!r} failed ({type(e).__name__}: {e})") from None
    obj: Any = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise AgentLoadError(f"agent {spec!r}: {target} has no attribute {attr!r}")
        obj = getattr(obj, part)
    if not callable(obj):
        raise AgentLoadError(f"agent {spec!r}: {attr} is not callable")
    source = getattr(module, "__file__", None)
    return obj, Path(source) if source else None


def is_factory(obj: Callable) -> bool:
    """Whether ``obj``'s first parameter is named ``model`` (the factory convention)."""
    try:
        params = list(inspect.signature(obj).parameters.values())
    except (TypeError, ValueError):
        return False
    return bool(params) and params[0].name == "model"


def make_policy(obj: Callable, model: EnvModel, spec: str) -> Callable:
    """The batch policy: ``obj`` itself, or what the factory ``obj(model)`` returns."""
    if not is_factory(obj):
        return obj
    try:
        policy = obj(model)
    except Exception as e:
        raise AgentLoadError(f"agent {spec!r}: the factory failed ({type(e).__name__}: {e})") from None
    if not callable(policy):
        raise AgentLoadError(f"agent {spec!r}: the factory returned {type(policy).__name__}, not a batch policy")
    return policy

"""Loading SB3 / sb3-contrib agent zips safely: no unpickling, the policy rebuilt from JSON and weights.

An SB3 zip holds ``data`` (JSON; values JSON cannot hold are cloudpickled under
``":serialized:"`` keys, next to a JSON summary of their first-level attributes),
``policy.pth`` (a state dict) and a few other members. ``SB3 ALGO.load`` unpickles
the ``":serialized:"`` values, so a zip from a stranger can run code. The safe path
here never decodes them. It rebuilds the policy from:

- the policy class, identified from its JSON summary (its module and the qualified
  names of the methods it defines) among the MLP policy classes of the registered
  algorithms (``ALGORITHMS``: PPO, A2C, SAC, TD3, DDPG, TQC, ARS, TRPO, CrossQ);
- the spaces, rebuilt from their JSON summaries (Box, Discrete, and Dict of vector Boxes);
- ``policy_kwargs`` in their JSON form: net_arch and the other plain values as
  stored, ``activation_fn`` by name among torch's activation modules, the default
  ``FlattenExtractor`` (``CombinedExtractor`` for Dict observations); the
  optimizer settings are dropped (they do not affect predictions);
- ``policy.pth`` through ``torch.load(..., weights_only=True)``, loaded strictly.

Sizes are checked before anything is read or built: a member declaring more bytes than
``MEMBER_LIMITS``, a space of more than ``MAX_SPACE_ENTRIES`` entries, and layer widths or
space sizes larger than any dimension of the tensors in ``policy.pth`` are refused.

Anything else (a custom policy class or features extractor, a value that is only
a pickle) is refused with a message naming ``--trust-agent``, which loads with
plain ``ALGO.load``. Predictions go through the policy's own ``predict`` (what
``ALGO.predict`` calls), deterministic unless asked otherwise, so they equal SB3's.

Discrete-action DQN and QR-DQN are refused as such (``unsupported_policy``): certify's
task families have continuous actions (and their ``ALGO.predict`` adds epsilon-greedy
exploration outside the policy, which a rebuilt policy would not reproduce). CNN
policies are refused as such too (the families observe vectors). Recurrent (``RecurrentPPO``, whose state
certify's batch rollout does not carry; refused with or without trust), CNN and
multi-input policies are not MLP policies of a registered algorithm: the safe path
refuses them.

A certify-specific member ``certify.json`` (see ``certify.agents.observations``)
may carry the observation transform the agent was trained with; a
``vecnormalize.pkl`` next to the zip is applied in evaluation mode
(``certify.agents.vecnormalize``).
"""

from __future__ import annotations

import contextlib
import importlib
import inspect
import io
import json
import re
import warnings
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from certify.agents.errors import TRUST_HINT, AgentLoadError, one_line
from certify.agents.observations import CERTIFY_MEMBER, ObservationTransform
from certify.agents.vecnormalize import ObservationNormalizer
from certify.errors import CertifyError

__all__ = ["ALGORITHMS", "AgentLoadError", "SB3Policy", "load_safe", "load_trusted", "read_zip"]


# --- algorithms ------------------------------------------------------------------------------
@dataclass(frozen=True)
class AlgorithmSpec:
    """How to recognise one algorithm's zips and rebuild its policy.

    Attributes:
        name: the algorithm's class name (what reports show).
        target: "module:Class" of the algorithm (imported only when needed).
        policies: names in the algorithm's ``policy_aliases`` that are MLP policies (``MultiInputPolicy``:
            MLPs over the concatenated entries of a Dict observation, as goal-conditioned agents use).
        construct: how the algorithm builds its policy: "on_policy" (with lr_schedule and
            use_sde), "off_policy" (with lr_schedule) or "no_schedule" (ARS).
        requires: keys of ``data`` that only this algorithm (among those sharing a policy class) saves.
        matches: an extra test on ``data`` (name of a function in ``_DATA_TESTS``), or None.
    """

    name: str
    target: str
    policies: tuple[str, ...] = ("MlpPolicy", "MultiInputPolicy")
    construct: str = "off_policy"
    requires: tuple[str, ...] = ()
    matches: str | None = None


def _is_ddpg(data: dict) -> bool:
    return data.get("policy_delay") == 1 and data.get("target_noise_clip") == 0.0


_DATA_TESTS = {"ddpg": _is_ddpg, "not_ddpg": lambda d: not _is_ddpg(d)}

# order matters where algorithms share a policy class: the more specific first
ALGORITHMS: dict[str, AlgorithmSpec] = {s.name.lower(): s for s in (
    AlgorithmSpec("TRPO", "sb3_contrib:TRPO", construct="on_policy", requires=("cg_max_steps",)),
    AlgorithmSpec("PPO", "stable_baselines3:PPO", construct="on_policy", requires=("clip_range", "n_epochs")),
    AlgorithmSpec("A2C", "stable_baselines3:A2C", construct="on_policy", requires=("normalize_advantage",)),
    AlgorithmSpec("SAC", "stable_baselines3:SAC"),
    AlgorithmSpec("DDPG", "stable_baselines3:DDPG", matches="ddpg"),
    AlgorithmSpec("TD3", "stable_baselines3:TD3", matches="not_ddpg"),
    AlgorithmSpec("TQC", "sb3_contrib:TQC"),
    AlgorithmSpec("CrossQ", "sb3_contrib:CrossQ"),
    AlgorithmSpec("ARS", "sb3_contrib:ARS", policies=("MlpPolicy", "LinearPolicy"), construct="no_schedule"),
)}


def _import(target: str) -> Any:
    module, _, name = target.partition(":")
    return getattr(importlib.import_module(module), name)


def algorithm_class(name: str) -> Any:
    """The SB3 algorithm class registered as ``name`` (case-insensitive)."""
    spec = ALGORITHMS.get(name.lower())
    if spec is None:
        raise AgentLoadError(f"unknown SB3 algorithm {name!r}; known: {', '.join(s.name for s in ALGORITHMS.values())}")
    return _import(spec.target)


# --- reading the zip -------------------------------------------------------------------------
@dataclass
class SB3Zip:
    """The members of an SB3 zip that safe loading reads (nothing unpickled)."""

    path: Path
    data: dict
    policy_state: dict
    sb3_version: str | None
    certify: dict | None = None
    members: list[str] = field(default_factory=list)


MEMBER_LIMITS = {"data": 64 * 2**20, CERTIFY_MEMBER: 16 * 2**20, "policy.pth": 2 * 2**30,
                 "_stable_baselines3_version": 2**10}
"""The largest uncompressed size (bytes) a zip may declare for each member safe loading reads.

SB3 writes ``data`` of kilobytes and MLP weights of megabytes; a member declaring more is
refused before it is read (a small zip can declare gigabytes of zeros). ``zipfile`` never
returns more than the declared size, so the declaration bounds what is read.
"""


def read_zip(path: str | Path, weights: bool = True) -> SB3Zip:
    """Read ``data`` (JSON), ``policy.pth`` (weights only), the SB3 version and ``certify.json``.

    ``weights=False`` leaves ``policy.pth`` unread (``policy_state`` is empty): for trusted
    loading, where SB3 reads it, and for looking at the spaces only.
    """
    import torch

    path = Path(path)
    if path.is_dir():
        raise AgentLoadError(f"{path}: a folder, not an agent zip")
    if not path.is_file():
        raise AgentLoadError(f"{path}: no such agent file")
    wanted = ["data", "_stable_baselines3_version", CERTIFY_MEMBER] + (["policy.pth"] if weights else [])
    try:
        with zipfile.ZipFile(path) as z:
            members = z.namelist()
            for need in ("data", "policy.pth"):
                if need not in members:
                    start = min((i.header_offset for i in z.infolist()), default=0)
                    hint = f"; the only zip archive found in it starts at byte {start}: the file looks truncated " \
                           f"or damaged" if start > 0 else ""
                    raise AgentLoadError(f"{path}: not an SB3 agent zip (no member {need!r}{hint})")
            raw: dict[str, bytes] = {}
            for name in wanted:
                if name not in members:
                    continue
                size = z.getinfo(name).file_size
                if size > MEMBER_LIMITS[name]:
                    raise AgentLoadError(f"{path}: member {name!r} declares {size} bytes, more than the "
                                         f"{MEMBER_LIMITS[name]} an SB3 agent zip holds; not read")
                raw[name] = z.read(name)
    except AgentLoadError:
        raise
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, OSError, ValueError) as e:
        raise AgentLoadError(f"{path}: not a readable SB3 agent zip ({type(e).__name__}: {e})") from None
    version = raw["_stable_baselines3_version"].decode(errors="replace").strip() \
        if "_stable_baselines3_version" in raw else None
    try:
        data = json.loads(raw["data"])
    except (ValueError, UnicodeDecodeError) as e:
        raise AgentLoadError(f"{path}: member 'data' is not JSON ({e})") from None
    if not isinstance(data, dict):
        raise AgentLoadError(f"{path}: member 'data' is not a JSON object")
    try:
        with warnings.catch_warnings():  # torch warns about pickle protocols on stderr; the refusal says it all
            warnings.simplefilter("ignore")
            state = torch.load(io.BytesIO(raw["policy.pth"]), map_location="cpu", weights_only=True) \
                if weights else {}
    except Exception as e:  # weights-only unpickler refusals, truncated files
        raise AgentLoadError(f"{path}: policy.pth is not a plain state dict ({_weights_refusal(e)}); "
                             f"{TRUST_HINT}") from None
    if not isinstance(state, dict):
        raise AgentLoadError(f"{path}: policy.pth does not hold a state dict")
    odd = [k for k, v in state.items() if not isinstance(k, str) or not isinstance(v, torch.Tensor)]
    if odd:
        raise AgentLoadError(f"{path}: policy.pth is not a state dict of named tensors (entry {odd[0]!r} holds "
                             f"{type(state[odd[0]]).__name__})")
    certify_doc = None
    if CERTIFY_MEMBER in raw:
        try:
            certify_doc = json.loads(raw[CERTIFY_MEMBER])
        except (ValueError, UnicodeDecodeError) as e:
            raise AgentLoadError(f"{path}: member {CERTIFY_MEMBER!r} is not JSON ({e})") from None
    return SB3Zip(path=path, data=data, policy_state=state, sb3_version=version, certify=certify_doc,
                  members=members)


def _weights_refusal(e: Exception) -> str:
    """The cause in torch's weights-only refusal (its full text is a multi-line advice with terminal codes)."""
    text = one_line(str(e), 10_000)
    m = re.search(r"WeightsUnpickler error: (.*?)(?:\. |$)", text)
    return one_line(m.group(1), 160) if m else f"{type(e).__name__}: {one_line(text, 160)}"


def observation_transform(doc: dict | None, path: Path) -> ObservationTransform | None:
    """The observation transform stored in ``certify.json`` (None if the zip has none)."""
    if doc is None or doc.get("observation") is None:
        return None
    if doc.get("format") != 1:
        raise AgentLoadError(f"{path}: {CERTIFY_MEMBER} has format {doc.get('format')!r}; this certify reads format 1")
    try:
        return ObservationTransform.from_json(doc["observation"])
    except CertifyError as e:
        raise AgentLoadError(f"{path}: {CERTIFY_MEMBER}: {e}") from None


# --- rebuilding from JSON --------------------------------------------------------------------
_FUNCTION_REPR = re.compile(r"<function ([\w.<>]+)\.\w+ at 0x[0-9a-f]+>")
_CLASS_REPR = re.compile(r"^<class '([\w.]+)'>$")


def _defined_class_name(entry: dict) -> str | None:
    """The class whose methods the JSON summary of a serialized class lists (None if it lists no method)."""
    names = {m.group(1) for v in entry.values() if isinstance(v, str) for m in [_FUNCTION_REPR.search(v)] if m}
    return names.pop() if len(names) == 1 else None


def identify(data: dict, path: Path) -> tuple[AlgorithmSpec, type]:
    """The algorithm and MLP policy class a zip's ``data`` describes, without unpickling anything."""
    entry = data.get("policy_class")
    if not isinstance(entry, dict) or "__module__" not in entry:
        raise AgentLoadError(f"{path}: data has no readable policy_class; {TRUST_HINT}")
    module, qualname = entry["__module__"], _defined_class_name(entry)
    for spec in ALGORITHMS.values():
        try:
            algo = _import(spec.target)
        except ImportError:
            continue
        for alias in spec.policies:
            cls = algo.policy_aliases.get(alias)
            if cls is None or cls.__module__ != module or cls.__qualname__ != qualname:
                continue
            if not all(k in data for k in spec.requires):
                continue
            if spec.matches is not None and not _DATA_TESTS[spec.matches](data):
                continue
            return spec, cls
    shown = f"{module}.{qualname}" if qualname else f"a class of {module}"
    reason = unsupported_policy(module, qualname or "")
    if reason is not None:
        raise AgentLoadError(f"{path}: policy class {shown}: {reason}")
    raise AgentLoadError(f"{path}: policy class {shown} is not an MLP policy of a known SB3 algorithm; {TRUST_HINT}")


_DISCRETE = {"stable_baselines3.dqn.policies": "DQN", "sb3_contrib.qrdqn.policies": "QR-DQN"}
DISCRETE_ALGORITHMS = {"dqn": "DQN", "qrdqn": "QR-DQN"}


def discrete_reason(name: str) -> str:
    return (f"{name} is a discrete-action algorithm, not supported: certify's task families have continuous "
            f"(Box) actions")


def unsupported_policy(module: str, qualname: str) -> str | None:
    """Why a policy class (module, qualified name) cannot be evaluated at all, with or without trust; else None."""
    if module == "sb3_contrib.common.recurrent.policies" or "Recurrent" in qualname or "Lstm" in qualname:
        return "recurrent policies are not supported (certify's rollouts carry no recurrent state)"
    if module in _DISCRETE:
        return discrete_reason(_DISCRETE[module])
    if "Cnn" in qualname:
        return ("CNN policies are not supported: certify's task families observe state vectors (or Dicts of "
                "them), not images")
    return None


def _parse_array(text: Any, shape: tuple[int, ...], dtype: np.dtype) -> np.ndarray | None:
    """Parse numpy's ``str()`` of an array (as SB3's JSON summary stores it); None if it was summarized."""
    if isinstance(text, (int, float)):
        return np.full(shape, text, dtype=dtype)
    if not isinstance(text, str) or "..." in text:
        return None
    tokens = text.replace("[", " ").replace("]", " ").split()
    try:
        values = np.array([float(t) for t in tokens], dtype=np.float64)
    except ValueError:
        return None
    if values.size != int(np.prod(shape)):
        return None
    return values.reshape(shape).astype(dtype)


MAX_SPACE_ENTRIES = 2**20
"""The most entries a space may declare (certify's families observe and act in vectors of tens of entries):
a larger declaration is a damaged ``data``, refused before any array of that size is made."""


def _checked_shape(shape: tuple[int, ...], name: str, path: Path) -> tuple[int, ...]:
    """``shape``, after making sure it is one a space of certify's families could have (``MAX_SPACE_ENTRIES``)."""
    if any(n < 0 for n in shape):
        raise AgentLoadError(f"{path}: {name} declares the shape {shape}, with a negative size")
    size = int(np.prod(shape, dtype=object))
    if size > MAX_SPACE_ENTRIES:
        raise AgentLoadError(f"{path}: {name} declares {size} entries (shape {shape}); certify's environments "
                             f"have vector spaces of at most {MAX_SPACE_ENTRIES}: the data is damaged")
    return shape


def rebuild_space(entry: Any, name: str, path: Path) -> spaces.Space:
    """A Box or Discrete space from its JSON summary in ``data``."""
    if not isinstance(entry, dict):
        raise AgentLoadError(f"{path}: data has no readable {name}")
    kind = entry.get(":type:", "")
    kind = kind if isinstance(kind, str) else ""
    try:
        if kind.endswith("spaces.box.Box'>"):
            shape = _checked_shape(tuple(int(n) for n in entry["_shape"]), name, path)
            dtype = np.dtype(entry["dtype"])
            low, high = _parse_array(entry.get("low"), shape, dtype), _parse_array(entry.get("high"), shape, dtype)
            if low is None or high is None:
                raise AgentLoadError(f"{path}: the bounds of {name} are not stored in readable form; {TRUST_HINT}")
            return spaces.Box(low=low, high=high, shape=shape, dtype=dtype)
        if kind.endswith("spaces.discrete.Discrete'>"):
            n = int(entry["n"])
            _checked_shape((n,), name, path)
            return spaces.Discrete(n, start=int(entry.get("start", 0)))
        if kind.endswith("spaces.dict.Dict'>"):
            return _rebuild_dict(entry.get("spaces"), name, path)
    except AgentLoadError:  # already says what is wrong (it is a ValueError too)
        raise
    except (KeyError, TypeError, ValueError) as e:
        raise AgentLoadError(f"{path}: cannot read {name} ({type(e).__name__}: {e})") from None
    raise AgentLoadError(f"{path}: {name} of type {kind or 'unknown'} is not supported (Box and Discrete are); "
                         f"{TRUST_HINT}")


_BOX_REPR = re.compile(r"'([^']+)': Box\((\S+), (\S+), \(([\d, ]*)\), (\w+)\)")


def _rebuild_dict(summary: Any, name: str, path: Path) -> spaces.Dict:
    """A Dict of vector Boxes from its summary ``"{'key': Box(low, high, (n,), dtype), ...}"``.

    Bounds are kept where the summary gives them as scalars and left unbounded where it
    gives arrays: for vector (non-image) observations they do not affect predictions.
    """
    if not isinstance(summary, str):
        raise AgentLoadError(f"{path}: the entries of {name} are not stored in readable form; {TRUST_HINT}")
    entries = _BOX_REPR.findall(summary)
    if not entries or len(entries) != summary.count(": "):
        raise AgentLoadError(f"{path}: {name} holds entries other than Boxes ({summary[:120]}); {TRUST_HINT}")
    out = {}
    for key, low, high, shape, dtype in entries:
        dt = np.dtype(dtype)
        if dt == np.uint8:
            raise AgentLoadError(f"{path}: {name}[{key!r}] is an image (uint8), not an MLP input; {TRUST_HINT}")

        def bound(text: str, fill: float) -> float:
            try:
                return float(text)
            except ValueError:
                return fill

        shp = _checked_shape(tuple(int(n) for n in shape.replace(" ", "").split(",") if n), f"{name}[{key!r}]", path)
        out[key] = spaces.Box(low=bound(low, -np.inf), high=bound(high, np.inf), shape=shp, dtype=dt)
    return spaces.Dict(out)


def _activation(text: Any, path: Path) -> type:
    import torch.nn as nn

    m = _CLASS_REPR.match(text) if isinstance(text, str) else None
    if m is not None:
        module, _, name = m.group(1).rpartition(".")
        cls = getattr(nn, name, None)
        if module in ("torch.nn.modules.activation", "torch.nn.modules.linear") and isinstance(cls, type) \
                and issubclass(cls, nn.Module) and cls.__module__ == module:
            return cls
    raise AgentLoadError(f"{path}: activation_fn {text!r} is not a torch activation; {TRUST_HINT}")


_DROPPED_KWARGS = ("optimizer_class", "optimizer_kwargs")
"""Optimizer settings: irrelevant for predictions, and classes in the JSON summary."""


def rebuild_policy_kwargs(entry: Any, policy_class: type, path: Path) -> dict:
    """``policy_kwargs`` from their JSON form (see the module docstring)."""
    if entry is None:
        return {}
    if not isinstance(entry, dict):
        raise AgentLoadError(f"{path}: policy_kwargs is not a JSON object; {TRUST_HINT}")
    serialized = ":serialized:" in entry
    allowed = set(inspect.signature(policy_class.__init__).parameters) - {"self", "observation_space",
                                                                          "action_space", "lr_schedule"}
    out: dict[str, Any] = {}
    for key, value in entry.items():
        if key in (":type:", ":serialized:") or key in _DROPPED_KWARGS:
            continue
        if key not in allowed:
            raise AgentLoadError(f"{path}: policy_kwargs {key!r} is not a parameter of {policy_class.__name__}; "
                                 f"{TRUST_HINT}")
        if key == "activation_fn":
            out[key] = _activation(value, path)
        elif key == "features_extractor_class":
            if value not in ("<class 'stable_baselines3.common.torch_layers.FlattenExtractor'>",
                             "<class 'stable_baselines3.common.torch_layers.CombinedExtractor'>"):
                raise AgentLoadError(f"{path}: features extractor {value!r} is not SB3's MLP default; {TRUST_HINT}")
        elif key == "features_extractor_kwargs":
            if value not in ({}, None):
                raise AgentLoadError(f"{path}: features_extractor_kwargs {value!r} not supported; {TRUST_HINT}")
        elif serialized and isinstance(value, str):  # str() of an object that only the pickle holds
            raise AgentLoadError(f"{path}: policy_kwargs {key!r} = {value!r} can only be unpickled; {TRUST_HINT}")
        else:
            out[key] = value
    return out


def _check_sizes(z: SB3Zip, obs_space: spaces.Space, act_space: spaces.Space, net_arch: Any) -> None:
    """Refuse sizes in ``data`` that the weights in ``policy.pth`` cannot have, before the policy is built.

    Every layer width in ``net_arch``, the (flattened) observation size and the action size
    is a dimension of one of the policy's tensors (a layer's output, the first layer's or the
    action layer's input, the action layer's output), so none can exceed the largest
    dimension of the tensors in ``policy.pth``: a larger one is a damaged ``data`` whose
    policy would not load anyway, and building it could take all the memory there is.
    """
    def flat(v: Any) -> list:  # a list of widths, a dict of them (pi, vf, qf), or old SB3's mix of both
        return [w for x in v for w in flat(x)] if isinstance(v, list) else \
            [w for x in v.values() for w in flat(x)] if isinstance(v, dict) else [v]

    widths = [] if net_arch is None else flat(net_arch)
    if any(isinstance(w, bool) or not isinstance(w, int) or w < 1 for w in widths):
        raise AgentLoadError(f"{z.path}: policy_kwargs net_arch {net_arch!r}: layer widths must be positive "
                             f"integers")
    largest = max((max(t.shape, default=1) for t in z.policy_state.values()), default=0)
    actions = int(act_space.n) if isinstance(act_space, spaces.Discrete) else spaces.flatdim(act_space)
    declared = {"net_arch width": max(widths, default=0), "observation size": spaces.flatdim(obs_space),
                "action size": actions}
    for what, size in declared.items():
        if size > largest:
            raise AgentLoadError(f"{z.path}: data declares a {what} of {size}, but no tensor in policy.pth has a "
                                 f"dimension above {largest}: data and weights do not belong together")


def _constant_schedule(_: float) -> float:
    return 0.0


def rebuild_policy(z: SB3Zip) -> tuple[AlgorithmSpec, Any]:
    """Construct the policy from the zip's JSON and load its weights (strict); returns (algorithm, policy)."""
    spec, cls = identify(z.data, z.path)
    obs_space = rebuild_space(z.data.get("observation_space"), "observation_space", z.path)
    act_space = rebuild_space(z.data.get("action_space"), "action_space", z.path)
    kwargs = rebuild_policy_kwargs(z.data.get("policy_kwargs"), cls, z.path)
    _check_sizes(z, obs_space, act_space, kwargs.get("net_arch"))
    try:
        if spec.construct == "on_policy":
            kwargs.setdefault("use_sde", bool(z.data.get("use_sde", False)))
            policy = cls(obs_space, act_space, _constant_schedule, **kwargs)
        elif spec.construct == "off_policy":
            policy = cls(obs_space, act_space, _constant_schedule, **kwargs)
        else:
            policy = cls(obs_space, act_space, **kwargs)
    except (TypeError, ValueError, AssertionError, KeyError) as e:
        raise AgentLoadError(f"{z.path}: cannot rebuild the {spec.name} policy from data "
                             f"({type(e).__name__}: {e}); {TRUST_HINT}") from None
    try:
        policy.load_state_dict(z.policy_state, strict=True)
    except (RuntimeError, KeyError, TypeError) as e:
        msg = one_line(str(e), 300)
        raise AgentLoadError(f"{z.path}: policy.pth does not fit the {spec.name} policy rebuilt from data "
                             f"({msg}); {TRUST_HINT}") from None
    policy.set_training_mode(False)
    return spec, policy


# --- the batch policy ------------------------------------------------------------------------
@dataclass
class SB3Policy:
    """A batch policy over environment observations: transform -> normalize -> SB3 ``predict``.

    ``predict`` is the policy's (safe path) or the algorithm's (trusted path); both
    are SB3's own prediction code. ``observes_time`` tells ``certify.rollout`` to
    pass the elapsed step count (for agents whose stored transform appends time),
    ``observes_task`` to pass every observation's task index (transforms that use the
    task: relative coordinates, ``relative`` being the family's map, or the task index).
    """

    predict: Any
    observation_space: spaces.Space
    action_space: spaces.Space
    deterministic: bool = True
    transform: ObservationTransform | None = None
    normalizer: ObservationNormalizer | None = None
    relative: Any = None

    @property
    def observes_time(self) -> bool:
        return self.transform is not None and self.transform.uses_time

    @property
    def observes_task(self) -> bool:
        return self.transform is not None and self.transform.uses_task

    def agent_obs(self, obs: np.ndarray, steps: np.ndarray | int | None = None,
                  tasks: np.ndarray | None = None) -> np.ndarray:
        """The observation the network sees, given the environment's (Dict observations pass as they are
        unless the transform picks an entry)."""
        if isinstance(obs, dict) and (self.transform is None or self.transform.key is None):
            if self.transform is not None or self.normalizer is not None:
                raise AgentLoadError("observation transforms and vecnormalize apply to array observations only")
            return obs
        o = obs if isinstance(obs, dict) else np.asarray(obs, dtype=np.float32)
        if self.transform is not None:
            o = self.transform(o, steps, tasks, self.relative)
        if self.normalizer is not None:
            o = self.normalizer(o)
        return o

    def __call__(self, obs: np.ndarray, steps: np.ndarray | int | None = None,
                 tasks: np.ndarray | None = None) -> np.ndarray:
        agent_obs = self.agent_obs(obs, steps, tasks)
        with _no_distribution_checks():
            actions, _ = self.predict(agent_obs, deterministic=self.deterministic)
        return np.asarray(actions)


@contextlib.contextmanager
def _no_distribution_checks() -> Iterator[None]:
    """torch's distribution argument checks off, restored afterwards (the checks only raise, never change values).

    A network with NaN weights gives NaN distribution parameters; with the checks on, torch
    raises a ValueError inside SB3's predict, and certify would report an internal error. Off,
    the NaN actions come out and the rollout refuses them, naming the agent
    (``certify.rollout.PolicyOutputError``).
    """
    from torch.distributions import Distribution

    saved = Distribution._validate_args
    Distribution.set_default_validate_args(False)
    try:
        yield
    finally:
        Distribution.set_default_validate_args(saved)


def load_safe(z: SB3Zip) -> tuple[AlgorithmSpec, SB3Policy]:
    spec, policy = rebuild_policy(z)
    return spec, SB3Policy(predict=policy.predict, observation_space=policy.observation_space,
                           action_space=policy.action_space)


def is_her(data: dict) -> bool:
    """Whether a zip's JSON ``data`` records SB3's ``HerReplayBuffer`` (whose ``ALGO.load`` needs an env)."""
    entry = data.get("replay_buffer_class")
    text = json.dumps(entry) if isinstance(entry, dict) else str(entry)
    return "HerReplayBuffer" in text or "her_replay_buffer" in text


def load_trusted(path: Path, algo: str | None, env_id: str | None = None,
                 data: dict | None = None) -> tuple[AlgorithmSpec, SB3Policy]:
    """Plain ``ALGO.load`` (unpickles the zip's serialized values: only with --trust-agent).

    A HER zip (``data`` records ``HerReplayBuffer``) is loaded with ``env=gymnasium.make(env_id)``:
    SB3 builds the replay buffer at load time and asserts without an env.
    """
    from stable_baselines3.common.save_util import load_from_zip_file

    if algo is not None:
        if algo.lower() in DISCRETE_ALGORITHMS:
            raise AgentLoadError(f"{path}: {discrete_reason(DISCRETE_ALGORITHMS[algo.lower()])}")
        spec = ALGORITHMS.get(algo.lower())
        if spec is None:
            raise AgentLoadError(f"unknown SB3 algorithm {algo!r}; known: "
                                 f"{', '.join(s.name for s in ALGORITHMS.values())}")
    else:
        try:
            loaded, _, _ = load_from_zip_file(path, device="cpu", load_data=True)
        except Exception as e:
            raise AgentLoadError(f"{path}: plain SB3 loading failed ({type(e).__name__}: {one_line(str(e))})") \
                from None
        spec = _algorithm_of_class(loaded.get("policy_class"), loaded, path)
    env = None
    if data is not None and is_her(data) and env_id is not None:
        import gymnasium as gym

        env = gym.make(env_id)
    try:
        model = _import(spec.target).load(path, env=env, device="cpu")
    except Exception as e:
        raise AgentLoadError(f"{path}: {spec.name}.load failed ({type(e).__name__}: {one_line(str(e))})") from None
    return spec, SB3Policy(predict=model.predict, observation_space=model.observation_space,
                           action_space=model.action_space)


def _algorithm_of_class(policy_class: Any, data: dict, path: Path) -> AlgorithmSpec:
    try:
        from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
    except ImportError:
        RecurrentActorCriticPolicy = ()  # noqa: N806
    if isinstance(policy_class, type) and RecurrentActorCriticPolicy and issubclass(policy_class,
                                                                                 RecurrentActorCriticPolicy):
        raise AgentLoadError(f"{path}: recurrent policies are not supported (certify's rollouts carry no "
                             f"recurrent state)")
    if isinstance(policy_class, type):
        reason = unsupported_policy(policy_class.__module__, policy_class.__qualname__)
        if reason is not None:
            raise AgentLoadError(f"{path}: policy class {policy_class.__qualname__}: {reason}")
    for spec in ALGORITHMS.values():
        try:
            algo = _import(spec.target)
        except ImportError:
            continue
        bases = tuple(algo.policy_aliases.values())
        if isinstance(policy_class, type) and issubclass(policy_class, bases) \
                and all(k in data for k in spec.requires) \
                and (spec.matches is None or _DATA_TESTS[spec.matches](data)):
            return spec
    raise AgentLoadError(f"{path}: cannot tell which SB3 algorithm saved this zip (policy class "
                         f"{getattr(policy_class, '__qualname__', policy_class)}); name it with --algo")

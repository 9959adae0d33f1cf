"""Certificates on disk: a torch state dict plus a JSON header, loaded with ``weights_only=True``.

The file is ``torch.save({"header": <JSON string>, "state_dict": {...}})``. The
header holds everything needed to rebuild the certificate without running code
from the file: format version, kind (parameterization, network, sizes), the
input normalization, the margin rule and eps per task of the family's default
tasks, the environment name and family parameters (``certify.make_model(env,
**params).family()`` rebuilds the family), the training configuration and log.
A certificate is identified by the sha256 of its file.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import torch

from certify.certificates.features import FeatureMap
from certify.certificates.margins import MarginRule
from certify.certificates.models import Certificate, CertificateError, parameterization
from certify.certificates.networks import build_network
from certify.files import atomic_path, sha256_file
from certify.tasks import TaskFamily

FORMAT = "certify-certificate"
VERSION = 1


def header_of(cert: Certificate) -> dict:
    net = cert.network
    if cert.model == "mlp":
        linears = [m for m in net.body if isinstance(m, torch.nn.Linear)]
        hidden, layers = linears[0].out_features, len(linears) - 1
    else:
        hidden, layers = net.lstm.hidden_size, net.lstm.num_layers
    return {
        "format": FORMAT,
        "version": VERSION,
        "kind": cert.kind,
        "param": cert.param,
        "model": cert.model,
        "sizes": {"input_dim": cert.features.input_dim, "hidden": hidden, "layers": layers},
        "features": cert.features.to_dict(),
        "margins": cert.margins.to_dict(),
        "eps": cert.eps_table(),
        "feed": cert.feed,
        "env": cert.env,
        "family": {"name": cert.family.name, "n_train": cert.family.n_train, "n_tasks": cert.family.n_tasks,
                   "params": cert.family_params},
        "training": cert.training,
    }


def save_certificate(cert: Certificate, path: str | os.PathLike) -> Path:
    """Write ``cert`` to ``path`` atomically (temporary file, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"header": json.dumps(header_of(cert), sort_keys=True),
               "state_dict": {k: v.detach().clone() for k, v in cert.network.state_dict().items()}}
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        torch.save(payload, f)
    return path


def read_header(path: str | os.PathLike) -> tuple[dict, dict]:
    """(header, state dict) of a certificate file; never runs code from the file."""
    path = Path(path)
    if not path.is_file():
        raise CertificateError(f"{path}: no such certificate file")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # pickle refused by weights_only, zip errors, truncated files
        # torch's own messages run to paragraphs of advice; the first sentence says what failed
        first = str(e).splitlines()[0].split(". ")[0][:120] if str(e) else ""
        why = f"{type(e).__name__}: {first}" if first else type(e).__name__
        raise CertificateError(f"{path}: not a certificate file ({why})") from None
    if not isinstance(payload, dict) or "header" not in payload or "state_dict" not in payload:
        raise CertificateError(f"{path}: not a certificate file (no header/state_dict)")
    try:
        header = json.loads(payload["header"])
    except (TypeError, ValueError) as e:
        raise CertificateError(f"{path}: certificate header is not JSON ({e})") from None
    if not isinstance(header, dict):
        raise CertificateError(f"{path}: not a certificate file (its header is not a JSON object)")
    if header.get("format") != FORMAT:
        raise CertificateError(f"{path}: not a certificate file (format {header.get('format')!r})")
    version = header.get("version", 0)
    if not isinstance(version, int):
        raise CertificateError(f"{path}: malformed certificate (format version {version!r})")
    if version > VERSION:
        raise CertificateError(f"{path}: certificate format version {header['version']} is newer than this certify")
    return header, payload["state_dict"]


def load_certificate(path: str | os.PathLike, family: TaskFamily | None = None) -> Certificate:
    """Load a certificate; the family is rebuilt from the header's env and parameters unless given."""
    header, state = read_header(path)
    try:
        if family is None:
            env = header.get("env")
            if not env:
                raise CertificateError(f"{path}: the certificate names no environment; pass its task family")
            from certify.envs import make_model

            family = make_model(env, **(header["family"].get("params") or {})).family()
        parameterization(header["param"])
        sizes = header["sizes"]
        net = build_network(header["model"], int(sizes["input_dim"]), int(sizes["hidden"]), int(sizes["layers"]))
        net.load_state_dict(state, strict=True)
        return Certificate(net, header["model"], header["param"], FeatureMap.from_dict(header["features"]),
                           MarginRule.from_dict(header["margins"]), family, feed=header.get("feed", "single"),
                           env=header.get("env"), family_params=dict(header["family"].get("params") or {}),
                           training=header.get("training") or {})
    except CertificateError:
        raise
    except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as e:
        # torch's own messages run to paragraphs of advice; the first sentence says what failed
        first = str(e).splitlines()[0].split(". ")[0][:120] if str(e) else ""
        why = f"{type(e).__name__}: {first}" if first else type(e).__name__
        raise CertificateError(f"{path}: malformed certificate ({why})") from None


def certificate_sha256(path: str | os.PathLike) -> str:
    """The sha256 of a certificate file (its identity in reports and counterexample files)."""
    return sha256_file(path)

"""One loader for every certificate file: a neural ``.pt`` certificate or a convex JSON certificate.

Both kinds present the same interface to the checker (``kind``, ``family``,
``check_input``, ``values``, ``eps_of``, ``bounds``) and to region verification
(``state_dim``, ``input_map``, ``head_layers``, ``eps``).
"""

from __future__ import annotations

import os

from certify.certificates.convex import ConvexCertificate, is_convex_file, load_convex_certificate
from certify.certificates.errors import CertificateError
from certify.certificates.features import FeatureMap
from certify.certificates.io import first_sentence, read_header
from certify.certificates.models import Certificate, parameterization
from certify.certificates.networks import build_network
from certify.conditions import MarginRule
from certify.tasks import TaskFamily


def load_certificate(path: str | os.PathLike, family: TaskFamily | None = None) -> Certificate | ConvexCertificate:
    """Load a certificate of either kind; the family is rebuilt from the file's env and parameters unless given."""
    if is_convex_file(path):
        return load_convex_certificate(path, family)
    return load_neural_certificate(path, family)


def load_neural_certificate(path: str | os.PathLike, family: TaskFamily | None = None) -> Certificate:
    """Load a neural certificate (``certify.certificates.io``'s format)."""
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
        # LSTM files written before the context read-out have the paper's recurrent one
        readout = sizes.get("readout", "recurrent") if header["model"] == "lstm" else None
        net = build_network(header["model"], int(sizes["input_dim"]), int(sizes["hidden"]), int(sizes["layers"]),
                            readout, sizes.get("activation"), int(sizes.get("members", 1)))
        net.load_state_dict(state, strict=True)
        return Certificate(net, header["model"], header["param"], FeatureMap.from_dict(header["features"]),
                           MarginRule.from_dict(header["margins"]), family, feed=header.get("feed", "single"),
                           env=header.get("env"), family_params=dict(header["family"].get("params") or {}),
                           training=header.get("training") or {})
    except CertificateError:
        raise
    except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as e:
        raise CertificateError(f"{path}: malformed certificate ({first_sentence(e)})") from None

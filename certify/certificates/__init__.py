"""Certificates of correct generalization (Definition 3.2) over MLP and LSTM networks.

``train_certificate(ts, family, model="mlp"|"lstm", param="structured"|"paper", seed=0, **config)``
returns ``(Certificate, TrainingLog)``; ``Certificate.values(ts)`` gives C at every
state of a trajectory set, ``Certificate.eps(i)`` the margin of task i,
``Certificate.save(path)`` / ``load_certificate(path)`` the file format and
``certificate_sha256(path)`` its identity. See ``models`` for the two
parameterizations, ``margins`` for the eps rule and ``training`` for the loss.
"""

from certify.certificates.features import FeatureMap
from certify.certificates.io import certificate_sha256, load_certificate, save_certificate
from certify.certificates.margins import MarginRule
from certify.certificates.models import PARAMETERIZATIONS, Certificate, CertificateError
from certify.certificates.networks import NETWORKS
from certify.certificates.training import TrainingConfig, TrainingLog, train_certificate

__all__ = [
    "Certificate",
    "CertificateError",
    "FeatureMap",
    "MarginRule",
    "NETWORKS",
    "PARAMETERIZATIONS",
    "TrainingConfig",
    "TrainingLog",
    "certificate_sha256",
    "load_certificate",
    "save_certificate",
    "train_certificate",
]

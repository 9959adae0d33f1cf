"""The certificates' error type (below ``models`` and ``io``, so that neither imports the other for it)."""

from certify.errors import CertifyError


class CertificateError(CertifyError, ValueError):
    """A certificate cannot be built, trained, loaded or applied to the given data."""

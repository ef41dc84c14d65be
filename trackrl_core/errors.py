"""One exception family for every input problem trackrl reports to a person.

Entry points catch :class:`TrackrlError` and print its message (which names the file or config key
and what was expected) instead of a traceback; see :func:`trackrl_core.stage.user_errors`.
"""


class TrackrlError(Exception):
    """A problem with the user's input, data or environment, stated in one clear message."""


class ArtifactError(TrackrlError):
    """An artifact file is missing, truncated, corrupt, or of another stage or schema version."""


class DataError(TrackrlError):
    """Source data (e.g. a DexYCB folder) is missing or malformed."""


class ConfigError(TrackrlError):
    """A config value is invalid (unknown name, impossible size, missing device...)."""

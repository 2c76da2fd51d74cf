"""Errors for users: each names the file or field, the bad value and the fix."""


class RwmuError(Exception):
    """Root of every error rwmu raises for bad input or bad state on disk."""


class ProfileError(RwmuError):
    """A robot profile is malformed or asks for something the ingest cannot do."""


class IngestError(RwmuError):
    """A log file cannot be turned into frames (not MCAP, no usable topics, ...)."""


class CatalogError(RwmuError):
    """A dataset name, version or catalog folder is wrong or damaged."""


class MixError(RwmuError):
    """A mixing recipe cannot be satisfied by its sources."""


class ConfigError(RwmuError, ValueError):
    """A setting out of range or of the wrong kind (a ValueError too, for callers that catch those)."""

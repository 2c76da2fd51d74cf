"""Errors of the world-model package."""

from rwmu_data.errors import RwmuError


class ModelError(RwmuError):
    """A world-model or training config is invalid, a checkpoint is damaged or does not fit its data."""

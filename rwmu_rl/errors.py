"""Errors for users of rwmu_rl: each names the file or field, the bad value and the fix.

One module, so that any part can raise any of them without importing another part (the task registry raised
``PolicyError`` through a lazy import of the PPO module). Each is also importable from the module it belongs to.
"""

from rwmu_data.errors import RwmuError


class PolicyError(RwmuError):
    """A policy checkpoint is missing or does not fit the task."""


class TaskError(RwmuError):
    """A task config value is out of range, or a task function got inputs it cannot use."""


class EnvError(RwmuError):
    """An environment is configured or called wrongly."""


class DomainError(RwmuError):
    """A domain config asks for an impossible value."""


class RobotError(RwmuError):
    """A robot model is malformed or does not match its name map."""


class CollectError(RwmuError):
    """A collection cannot run as configured."""


class ImaginationError(RwmuError):
    """An imagination config is invalid, or the world model, dataset and task do not fit together."""


class SACError(RwmuError):
    """A SAC config is invalid or a SAC policy checkpoint does not fit."""


class ReproError(RwmuError):
    """A paper experiment (``rwmu-repro``) is configured wrongly, or one of its steps failed."""


__all__ = ["CollectError", "DomainError", "EnvError", "ImaginationError", "PolicyError", "ReproError", "RobotError",
           "SACError", "TaskError"]

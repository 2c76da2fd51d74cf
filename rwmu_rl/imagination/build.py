"""Everything an imagination loads before its first step: models, start histories, task, policies.

``build_imagination`` turns an ``ImaginationConfig`` into ready objects (:class:`ImaginationParts`), so that the
env itself only steps them. Loading, layout checks and the encoded history pool happen here once; the order of the
generator's draws (commands, then the pool) is the env's contract with its seed.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import torch

from rwmu_data.dataset import Frames, read_frames
from rwmu_data.profile import Profile, load_profile
from rwmu_models.errors import ModelError
from rwmu_models.model import ACTION_KEY, PRIVILEGED_KEY, STATE_KEY, WorldModel
from rwmu_models.stack import ModelStack
from rwmu_rl.errors import ImaginationError
from rwmu_rl.imagination.config import ImaginationConfig
from rwmu_rl.imagination.loading import load_fitting_policy, load_penalty_model, stack_models
from rwmu_rl.imagination.starts import StartHistories
from rwmu_rl.imagination.tasks import ImaginedTask, imagined_task
from rwmu_rl.tasks.reach.config import ReachTaskConfig
from rwmu_rl.tasks.velocity.config import VelocityTaskConfig


@dataclass
class ImaginationParts:
    """The loaded, mutually checked pieces one ``ImaginationEnv`` steps."""

    model: WorldModel
    """The dynamics model (a ``ModelStack`` with ``ensemble_with``), frozen in eval mode on the env's device."""
    penalty_model: WorldModel | None
    """The ensemble that prices u instead of ``model`` (``penalty_model``); None: ``model``'s own heads."""
    domain: int | None
    """Index of ``config.domain`` among ``model``'s domains; None for a model without a domain input."""
    penalty_domain: int | None
    """The same for ``penalty_model``."""
    histories: StartHistories
    """The dataset's start histories on the env's device."""
    task: VelocityTaskConfig | ReachTaskConfig
    """The task scored (``config.task``, filled in from the registry where the config left it open)."""
    profile: Profile
    """The robot profile of the layouts."""
    generator: torch.Generator
    """The env's one generator (``config.seed``): commands, starts, heads, noise and pushes draw from it in turn."""
    scorer: ImaginedTask
    """The task's side of imagination: observation, commands, reward and failure rules (:mod:`.tasks`)."""
    behaviour: torch.nn.Module | None
    """The ``behaviour_policy`` (observation -> mean action); None: off."""
    pool_start: torch.Tensor | None = None
    """(history_pool,) first dataset rows of the pre-encoded start histories; None: fresh histories per reset."""
    pool_hidden: torch.Tensor | None = None
    """(gru_layers, history_pool, gru_hidden) GRU states after each pooled history's first M - 1 frames."""
    dataset_ref: str | None = None
    """The dataset version the histories came from, as the catalog resolves it."""
    model_lineage: dict = field(default_factory=dict)
    """The world-model checkpoint's lineage (its training data); empty for a model handed in."""


def build_imagination(config: ImaginationConfig, *, model: WorldModel | None = None,
                      histories: StartHistories | Frames | None = None,
                      profile: Profile | None = None) -> ImaginationParts:
    """Load (or take) the world model, the start histories, the task and the policies ``config`` names.

    Fills in ``config.task`` and ``config.action_scale`` from the registry where they are None, so that the
    config stored with a policy says what was run.

    Args:
        config: the imagination settings.
        model: a world model to use instead of loading ``config.world_model`` (tests, notebooks).
        histories: start histories (or a dataset's frames) instead of reading ``config.dataset``.
        profile: the robot profile of the layouts; None: the dataset's (or the task's robot).

    Raises:
        ImaginationError: the model, the dataset and the task disagree on widths or robot.
    """
    c, device = config, torch.device(config.device)
    lineage: dict = {}
    if model is None:
        from rwmu_models.checkpoint import load_world_model

        model, ckpt = load_world_model(c.world_model, map_location=device)
        lineage = ckpt.get("lineage") or {}
    if c.ensemble_with and not isinstance(model, ModelStack):
        model = stack_models(model, c.ensemble_with, device)
    model = model.to(device).eval()  # stepped under no_grad: the model is frozen here
    if c.uncertainty is not None:
        from rwmu_models.config import UncertaintyConfig

        model.config = replace(model.config, uncertainty=UncertaintyConfig.parse(c.uncertainty))
    penalty_model = load_penalty_model(c.penalty_model, model, c.uncertainty, device) \
        if c.penalty_model is not None else None
    dataset_ref = c.dataset
    if histories is None or isinstance(histories, Frames):
        frames = histories
        if frames is None:
            from rwmu_data.catalog import Catalog

            catalog = Catalog(c.catalog)
            dataset_ref = str(catalog.resolve(c.dataset))
            profile = profile or catalog.profile(c.dataset)
            frames = read_frames(Path(catalog.checked_path(c.dataset)), keys=[STATE_KEY, ACTION_KEY, PRIVILEGED_KEY])
        histories = StartHistories.from_frames(frames, c.history, device, episode_start=c.starts == "episode_start")
    if c.task is None or c.action_scale is None:
        _fill_task(c, profile.name if profile is not None else "anymal_d")
    task = c.task
    profile = profile or load_profile(task.robot if isinstance(task, VelocityTaskConfig) else "franka_reach")
    generator = torch.Generator(device=device).manual_seed(c.seed)
    scorer = imagined_task(task, profile, c.num_envs, generator, device, c.gravity == "integrated")
    _check_layout(model, histories, scorer)
    parts = ImaginationParts(
        model=model, penalty_model=penalty_model, domain=_domain_of(model, c.domain),
        penalty_domain=_domain_of(penalty_model, c.domain) if penalty_model is not None else None,
        histories=histories, task=task, profile=profile, generator=generator, scorer=scorer, behaviour=None,
        dataset_ref=dataset_ref, model_lineage=lineage)
    parts.pool_start, parts.pool_hidden = encode_pool(parts, c.history_pool, c.history)
    if c.behaviour_policy is not None:
        parts.behaviour = load_fitting_policy(Path(c.behaviour_policy), "behaviour_policy", scorer.num_obs,
                                              scorer.num_actions, device)
    return parts


def history_rows(start: torch.Tensor, history: int) -> torch.Tensor:
    """Dataset rows of the M-frame histories starting at ``start`` (k,). Shape: (k, M)."""
    return start[:, None] + torch.arange(history, device=start.device)


@torch.no_grad()
def encode_pool(parts: ImaginationParts, size: int, history: int,
                chunk: int = 4096) -> tuple[torch.Tensor | None, torch.Tensor | None]:
    """Draw ``size`` start histories and their GRU states (gru_layers, size, gru_hidden); (None, None) for 0.

    Chunked so that a pool of many thousand histories never holds all their GRU activations at once."""
    if size == 0:
        return None, None
    h, gen = parts.histories, parts.generator
    start = h.starts[torch.randint(len(h.starts), (size,), generator=gen, device=gen.device)]
    hidden = []
    for lo in range(0, size, chunk):
        rows = history_rows(start[lo:lo + chunk], history)[:, :-1]
        hidden.append(parts.model.warmup(h.state[rows], h.action[rows], domain=parts.domain))
    return start, torch.cat(hidden, dim=1)


def _domain_of(model: WorldModel, domain: str) -> int | None:
    if not model.config.domains:
        return None
    try:
        return model.domain_index(domain)
    except ModelError as err:
        raise ImaginationError(f"`domain` {domain!r}: {err}") from None


def _fill_task(config: ImaginationConfig, robot: str) -> None:
    """The registry's task and action scale for ``robot``, where the config leaves them to the dataset."""
    from rwmu_rl.tasks.registry import TASKS, task_of_profile

    info = TASKS[task_of_profile(robot)]
    if config.task is None:
        config.task = info.resolve("task_config")()
    if config.action_scale is None:
        config.action_scale = info.action_scale


def _check_layout(model: WorldModel, h: StartHistories, scorer: ImaginedTask) -> None:
    mc = model.config
    scorer.check(mc, mc.state_dim)
    widths = {"state": (mc.state_dim, h.state.shape[1]), "action": (mc.action_dim, h.action.shape[1]),
              "privileged": (mc.privileged_dim, 0 if h.privileged is None else h.privileged.shape[1])}
    for name, (model_dim, data_dim) in widths.items():
        if model_dim != data_dim:
            raise ImaginationError(f"the world model's {name} width is {model_dim} but the dataset's is "
                                   f"{data_dim}; use a world model trained on this robot's data")
    if mc.action_dim != scorer.num_actions:
        raise ImaginationError(f"the world model acts on {mc.action_dim} joints, the task on {scorer.num_actions}")


__all__ = ["ImaginationParts", "build_imagination", "encode_pool", "history_rows"]

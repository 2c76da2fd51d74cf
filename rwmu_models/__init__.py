"""RWM / RWM-U world models: a shared GRU trunk with B bootstrap heads, autoregressive training, checkpoints."""

from rwmu_models.checkpoint import load_checkpoint, load_world_model
from rwmu_models.config import TrainConfig, UncertaintyConfig, WorldModelConfig
from rwmu_models.errors import ModelError
from rwmu_models.loss import forecast_loss
from rwmu_models.model import WorldModel, normalization_stats
from rwmu_models.train import TrainResult, WorldModelTrainer, build_trainer, train_world_model

__all__ = [
    "ModelError",
    "TrainConfig",
    "TrainResult",
    "UncertaintyConfig",
    "WorldModel",
    "WorldModelConfig",
    "WorldModelTrainer",
    "build_trainer",
    "forecast_loss",
    "load_checkpoint",
    "load_world_model",
    "normalization_stats",
    "train_world_model",
]

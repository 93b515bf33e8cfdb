"""TorchRL's loss configs as a Hydra config group, with REDQ and CrossQ in the same style.

TorchRL 0.15 ships a dataclass per loss (``torchrl.trainers.algorithms.configs.objectives``:
``SACLossConfig``, ``TD3LossConfig``, ``DDPGLossConfig``, ``IQLLossConfig``, …), each with a
``_target_`` that builds the loss and, given ``gamma``, its value estimator.
:func:`register_loss_configs` stores them (and :class:`REDQLossConfig`,
:class:`CrossQLossConfig`, which TorchRL has losses but no configs for) in the ConfigStore group
``torchrl_loss``, so that ``conf/algo/loss/<name>.yaml`` takes one as its ``module`` schema:

.. code-block:: yaml

    defaults:
      - /torchrl_loss@module: ddpg
      - _self_

Importing TorchRL's config package registers all of its groups; those whose names are also
groups of ours (``env``, ``logger``: TorchRL's ``logger/csv`` would become the schema of our
``conf/logger/csv.yaml``) are taken out of the store again (:func:`register_loss_configs`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from hydra.core.config_store import ConfigStore
from torchrl.objectives import CrossQLoss, REDQLoss
from torchrl.trainers.algorithms.configs.objectives import (
    DDPGLossConfig,
    IQLLossConfig,
    LossConfig,
    SACLossConfig,
    TD3LossConfig,
)

from torchrl_oscar.config_files import CONF_DIR

__all__ = [
    "LOSS_CONFIGS",
    "LOSS_CONFIG_GROUP",
    "CrossQLossConfig",
    "REDQLossConfig",
    "make_crossq_loss",
    "make_redq_loss",
    "register_loss_configs",
]

#: the ConfigStore group the loss schemas are stored in
LOSS_CONFIG_GROUP = "torchrl_loss"


@dataclass
class REDQLossConfig(LossConfig):
    """Hydra fields for :class:`~torchrl.objectives.REDQLoss` (TorchRL has the loss, no config):
    an ensemble of ``num_qvalue_nets`` critics, targets from a random ``sub_sample_len`` of them.
    """

    actor_network: Any = None
    qvalue_network: Any = None
    num_qvalue_nets: int = 10
    sub_sample_len: int = 2
    loss_function: str = "smooth_l1"
    alpha_init: float = 1.0
    min_alpha: float = 0.1
    max_alpha: float = 10.0
    action_spec: Any = None
    fixed_alpha: bool = False
    target_entropy: str | float = "auto"
    delay_qvalue: bool = True
    gamma: float | None = None
    separate_losses: bool = False
    reduction: str | None = None
    deactivate_vmap: bool = False
    _target_: str = "torchrl_oscar.training.loss_configs.make_redq_loss"


@dataclass
class CrossQLossConfig(LossConfig):
    """Hydra fields for :class:`~torchrl.objectives.CrossQLoss` (TorchRL has the loss, no
    config): SAC without target networks, on batch-renormalised critics."""

    actor_network: Any = None
    qvalue_network: Any = None
    num_qvalue_nets: int = 2
    loss_function: str = "smooth_l1"
    alpha_init: float = 1.0
    min_alpha: float | None = None
    max_alpha: float | None = None
    action_spec: Any = None
    fixed_alpha: bool = False
    target_entropy: str | float = "auto"
    gamma: float | None = None
    separate_losses: bool = False
    reduction: str | None = None
    deactivate_vmap: bool = False
    _target_: str = "torchrl_oscar.training.loss_configs.make_crossq_loss"


def make_redq_loss(*args: Any, gamma: float | None = None, **kwargs: Any) -> REDQLoss:
    """``REDQLoss(*args, **kwargs)`` with its value estimator at ``gamma`` (when given)."""
    return _with_gamma(REDQLoss(*args, **kwargs), gamma)


def make_crossq_loss(*args: Any, gamma: float | None = None, **kwargs: Any) -> CrossQLoss:
    """``CrossQLoss(*args, **kwargs)`` with its value estimator at ``gamma`` (when given)."""
    return _with_gamma(CrossQLoss(*args, **kwargs), gamma)


def _with_gamma(loss, gamma: float | None):
    if gamma is not None:
        loss.make_value_estimator(gamma=float(gamma))
    return loss


#: option name in the ``torchrl_loss`` group -> its schema (TorchRL's where it has one)
LOSS_CONFIGS: dict[str, type[LossConfig]] = {
    "sac": SACLossConfig,
    "td3": TD3LossConfig,
    "ddpg": DDPGLossConfig,
    "iql": IQLLossConfig,
    "redq": REDQLossConfig,
    "crossq": CrossQLossConfig,
}


def register_loss_configs() -> None:
    """Store :data:`LOSS_CONFIGS` in the ConfigStore group :data:`LOSS_CONFIG_GROUP`, and drop
    the groups TorchRL registered under the names of our config groups (idempotent; called
    where the configs are composed)."""
    store = ConfigStore.instance()
    ours = {path.name for path in CONF_DIR.iterdir() if path.is_dir()} - {"hydra"}
    for group in ours:
        store.repo.pop(group, None)
    for name, node in LOSS_CONFIGS.items():
        store.store(group=LOSS_CONFIG_GROUP, name=name, node=node)

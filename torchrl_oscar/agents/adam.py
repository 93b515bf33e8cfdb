"""Adam over parameters stacked along a leading seed dim, with a step count per seed.

``torch.optim.Adam`` keeps one step count per tensor. When K seeds share a stacked tensor and a
seed sits an update out (its real episode has ended while the others' go on, or it imagines
fewer steps), that seed must neither move nor count the step, or its bias correction drifts
from the run it stands for. This optimiser applies ``torch.optim.Adam``'s update
(``amsgrad=False``, no weight decay) to the active seeds only, with the ``_foreach`` kernels
``torch.optim.Adam(foreach=True)`` uses, and no host synchronisation.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch

__all__ = ["SeedStackedAdam"]


class SeedStackedAdam:
    """Adam on tensors whose leading dim is the seed (``[K, ...]``), one step count per seed.

    Args:
        params: leaf tensors of shape ``[K, ...]`` (all with the same ``K``).
        lr: learning rate.
        betas: Adam's ``(β1, β2)``.
        eps: added to the denominator.
        compile: ``torch.compile`` the update, which fuses its element-wise passes over the
            parameters and moments into one loop per tensor (the same arithmetic).
    """

    def __init__(
        self,
        params: Sequence[torch.Tensor],
        lr: float,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
        compile: bool = False,
    ) -> None:
        self.params = list(params)
        if not self.params:
            raise ValueError("SeedStackedAdam got no parameters")
        k = self.params[0].shape[0]
        if any(p.ndim == 0 or p.shape[0] != k for p in self.params):
            raise ValueError(f"every parameter must lead with the seed dim K={k}")
        if not lr > 0:
            raise ValueError(f"lr must be > 0, got {lr}")
        self.n_seeds = k
        self.lr, self.betas, self.eps = float(lr), (float(betas[0]), float(betas[1])), float(eps)
        device = self.params[0].device
        self.steps = torch.zeros(k, dtype=torch.float64, device=device)
        self.exp_avg = [
            torch.zeros_like(p, memory_format=torch.preserve_format) for p in self.params
        ]
        self.exp_avg_sq = [torch.zeros_like(p) for p in self.params]
        self._update = (
            torch.compile(self._foreach_update, dynamic=False) if compile else self._foreach_update
        )

    def zero_grad(self) -> None:
        for p in self.params:
            p.grad = None

    def _per_seed(self, values: torch.Tensor) -> list[torch.Tensor]:
        """``[K]`` values shaped to broadcast against each parameter."""
        return [values.view(-1, *([1] * (p.ndim - 1))) for p in self.params]

    @torch.no_grad()
    def step(self, active: torch.Tensor | None = None) -> None:
        """One Adam step for the seeds in ``active`` (bool ``[K]``; ``None``: all of them)."""
        if any(p.grad is None for p in self.params):
            raise RuntimeError("SeedStackedAdam.step: some parameters have no gradient")
        grads = [p.grad for p in self.params]
        beta1, beta2 = self.betas
        if active is None:
            self.steps += 1
            olds = None
        else:
            active = active.to(self.steps.device, torch.bool)
            self.steps += active.to(self.steps.dtype)
            olds = [t.clone() for t in (*self.params, *self.exp_avg, *self.exp_avg_sq)]
        # seeds that have never stepped keep step 0: clamp only guards the division
        steps = self.steps.clamp_min(1)
        dtype = self.params[0].dtype
        step_size = (self.lr / (1 - beta1**steps)).to(dtype)
        bias_correction2_sqrt = (1 - beta2**steps).sqrt().to(dtype)
        self._update(
            self.params,
            grads,
            self.exp_avg,
            self.exp_avg_sq,
            self._per_seed(step_size),
            self._per_seed(bias_correction2_sqrt),
        )
        if olds is not None:
            news = [*self.params, *self.exp_avg, *self.exp_avg_sq]
            masks = self._per_seed(active) * 3
            for new, old, mask in zip(news, olds, masks, strict=True):
                new.copy_(torch.where(mask, new, old))

    def _foreach_update(self, params, grads, exp_avg, exp_avg_sq, step_size, bc2_sqrt) -> None:
        """Adam's moment and parameter update, in ``torch.optim.Adam(foreach=True)``'s kernels."""
        beta1, beta2 = self.betas
        torch._foreach_lerp_(exp_avg, grads, 1 - beta1)
        torch._foreach_mul_(exp_avg_sq, beta2)
        torch._foreach_addcmul_(exp_avg_sq, grads, grads, 1 - beta2)
        denom = torch._foreach_sqrt(exp_avg_sq)
        torch._foreach_div_(denom, bc2_sqrt)
        torch._foreach_add_(denom, self.eps)
        update = torch._foreach_mul(exp_avg, step_size)
        torch._foreach_div_(update, denom)
        torch._foreach_sub_(params, update)

    def state_dict(self) -> dict[str, Any]:
        return {
            "steps": self.steps.clone(),
            "exp_avg": [t.clone() for t in self.exp_avg],
            "exp_avg_sq": [t.clone() for t in self.exp_avg_sq],
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.steps.copy_(state["steps"])
        for dst, src in zip(self.exp_avg, state["exp_avg"], strict=True):
            dst.copy_(src)
        for dst, src in zip(self.exp_avg_sq, state["exp_avg_sq"], strict=True):
            dst.copy_(src)

    def seed_state(self, k: int | slice) -> dict[str, Any]:
        """Seed ``k``'s moments and step count (copies, not views)."""
        return {
            "step": self.steps[k].clone(),
            "exp_avg": [t[k].clone() for t in self.exp_avg],
            "exp_avg_sq": [t[k].clone() for t in self.exp_avg_sq],
        }

    def load_seed_state(self, k: int | slice, state: dict[str, Any]) -> None:
        """Write one seed's state (see :meth:`seed_state`) into slot ``k``."""
        self.steps[k] = state["step"].to(self.steps)
        for dst, src in zip(self.exp_avg, state["exp_avg"], strict=True):
            dst[k].copy_(src)
        for dst, src in zip(self.exp_avg_sq, state["exp_avg_sq"], strict=True):
            dst[k].copy_(src)

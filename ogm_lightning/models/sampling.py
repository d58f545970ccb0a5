"""Scheduled sampling for training recurrent predictors (Bengio et al., 2015; PredRNN-V2's reverse
variant, Wang et al., 2022).

A mask ``(B, T − 2)`` tells, for the inputs of steps ``1 … T − 2`` (step 0 always sees ground
truth), whether the model reads the ground-truth frame (True) or its own previous prediction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ogm_lightning.errors import ConfigError

MODES = ("linear", "reverse", "teacher", "none")


@dataclass
class ScheduledSampling:
    """Schedule of the probability of feeding ground truth instead of the model's prediction.

    Modes:
        ``linear``: context steps see ground truth; later steps see it with probability
            ``eta(step)`` decaying linearly from ``start`` to ``end`` over ``decay_steps`` optimiser
            steps (the PredRNN++ reference: 1 → 0 at 2e-5 per iteration).
        ``reverse``: as PredRNN-V2: future steps as ``linear`` (from 0.5), and context steps see
            ground truth with a probability rising from 0.5 to 1 (exponentially, time constant
            ``reverse_alpha`` steps) so the model learns to rely on its own long-term dynamics.
        ``teacher``: always ground truth (teacher forcing).
        ``none``: never ground truth after the context (closed loop, as at test time).
    """

    mode: str = "linear"
    start: float = 1.0
    end: float = 0.0
    decay_steps: int = 1000
    reverse_alpha: float = 500.0

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ConfigError(
                f"unknown scheduled sampling mode {self.mode!r}; valid: {', '.join(MODES)}"
            )
        if not (0.0 <= self.end <= 1.0 and 0.0 <= self.start <= 1.0):
            raise ConfigError("scheduled sampling start and end must lie in [0, 1]")
        if self.decay_steps < 1 or self.reverse_alpha <= 0:
            raise ConfigError("scheduled sampling decay_steps must be >= 1 and reverse_alpha > 0")

    def future_prob(self, step: int) -> float:
        """Probability of ground truth for inputs after the context at optimiser step ``step``."""
        if self.mode == "teacher":
            return 1.0
        if self.mode == "none":
            return 0.0
        start = 0.5 if self.mode == "reverse" else self.start
        frac = min(max(step, 0) / self.decay_steps, 1.0)
        return start + (self.end - start) * frac

    def context_prob(self, step: int) -> float:
        """Probability of ground truth for inputs inside the context."""
        if self.mode != "reverse":
            return 1.0
        return 1.0 - 0.5 * math.exp(-max(step, 0) / self.reverse_alpha)

    def mask(
        self,
        batch: int,
        frames: int,
        context: int,
        step: int,
        *,
        device: torch.device | str = "cpu",
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """Bool mask ``(batch, frames − 2)``: True where step ``t`` (1-based) reads ground truth."""
        n = max(frames - 2, 0)
        t = torch.arange(1, n + 1, device=device)
        p = torch.where(
            t < context,
            torch.tensor(self.context_prob(step), device=device),
            torch.tensor(self.future_prob(step), device=device),
        )
        u = torch.rand(batch, n, device=device, generator=generator)
        return u < p.expand(batch, n)

"""One row of a result table: :class:`TableRow` (built by the tables, the skill rows and the
readers alike)."""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["TableRow"]


@dataclass
class TableRow:
    """One run's metrics at one horizon for one channel.

    ``stats[m] = (mean, std, n)`` unscaled (MSE as a fraction, not x10^-2); ``change[m]`` the
    per-cent change of the mean against the baseline row (``None``: baseline itself or undefined).
    """

    horizon: int
    channel: str
    stats: dict[str, tuple[float, float, int]]
    run: str = ""
    change: dict[str, float | None] = field(default_factory=dict)

"""Collision tests between agents over time, and the priority rule that drops colliding agents."""

from __future__ import annotations

import numpy as np


def _agent_circles(poses: np.ndarray, length: float, width: float, disc: bool) -> np.ndarray:
    """Cover an agent's footprint with circles: ``(T, C, 3)`` ``(x, y, r)``."""
    if disc:
        return np.concatenate(
            [poses[:, None, :2], np.full((len(poses), 1, 1), length / 2)], axis=-1
        )
    n = max(1, int(np.ceil(length / width)))
    offs = (np.arange(n) + 0.5) / n * length - length / 2
    r = np.hypot(length / (2 * n), width / 2)  # circumscribes each slice: never misses an overlap
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    x = poses[:, 0:1] + c * offs[None, :]
    y = poses[:, 1:2] + s * offs[None, :]
    return np.stack([x, y, np.full_like(x, r)], axis=-1)


def _rect_overlap(
    p1: np.ndarray, s1: tuple[float, float], p2: np.ndarray, s2: tuple[float, float]
) -> np.ndarray:
    """Separating-axis test of two oriented rectangles over time: ``(T,)`` bool."""

    def axes(p: np.ndarray) -> list[np.ndarray]:
        c, s = np.cos(p[:, 2]), np.sin(p[:, 2])
        return [np.stack([c, s], -1), np.stack([-s, c], -1)]

    d = p2[:, :2] - p1[:, :2]
    a1, a2 = axes(p1), axes(p2)
    overlap = np.ones(len(p1), bool)
    for ax in a1 + a2:
        r1 = s1[0] / 2 * np.abs((a1[0] * ax).sum(-1)) + s1[1] / 2 * np.abs((a1[1] * ax).sum(-1))
        r2 = s2[0] / 2 * np.abs((a2[0] * ax).sum(-1)) + s2[1] / 2 * np.abs((a2[1] * ax).sum(-1))
        overlap &= np.abs((d * ax).sum(-1)) <= r1 + r2
    return overlap


def _collides(a: tuple, b: tuple) -> bool:
    """Whether two agents ``(poses, length, width, disc)`` overlap at any time step."""
    (pa, la, wa, da), (pb, lb, wb, db) = a, b
    ca, cb = _agent_circles(pa, la, wa, da), _agent_circles(pb, lb, wb, db)
    d = np.hypot(ca[:, :, None, 0] - cb[:, None, :, 0], ca[:, :, None, 1] - cb[:, None, :, 1])
    close = (d < ca[:, :, None, 2] + cb[:, None, :, 2]).any(axis=(1, 2))
    if not close.any():
        return False
    if da or db:
        return True  # circles are exact for discs, and conservative enough for a disc vs a car
    return bool(_rect_overlap(pa[close], (la, wa), pb[close], (lb, wb)).any())


def _resolve_collisions(agents: list[tuple], fixed: list[tuple]) -> list[int]:
    """Indices of ``agents`` kept: each must not overlap ``fixed`` nor any earlier kept agent."""
    kept: list[int] = []
    for i, a in enumerate(agents):
        # Cheap reject: trajectories whose bounding boxes are far apart cannot touch.
        lo_a = a[0][:, :2].min(0) - max(a[1], a[2])
        hi_a = a[0][:, :2].max(0) + max(a[1], a[2])
        ok = True
        for b in fixed + [agents[j] for j in kept]:
            lo_b = b[0][:, :2].min(0) - max(b[1], b[2])
            hi_b = b[0][:, :2].max(0) + max(b[1], b[2])
            if (lo_a > hi_b).any() or (lo_b > hi_a).any():
                continue
            if _collides(a, b):
                ok = False
                break
        if ok:
            kept.append(i)
    return kept

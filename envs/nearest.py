"""The k nearest other agents of a set of agents, as a range sensor reports them.

Shared by the v1 leaders' cooperation block (:mod:`cplx_marl.envs.cooperation`) and the
general follower layout's sensing block (:mod:`cplx_marl.envs.follower_general`); its own
module so that neither imports the other.
"""

from __future__ import annotations

import numpy as np


def nearest_others(x: np.ndarray, v: np.ndarray, rows: slice, k: int, radius: float) -> np.ndarray:
    """``(B, len(rows), k (2 d + 1))``: for each agent of ``rows`` (a slice of ``0..n``) its
    ``k`` nearest other agents within ``radius``, nearest first, ``[p_j - p_i, v_j - v_i,
    1]``; empty slots are all 0 (the leaders' block uses ``slice(0, m)``, the followers'
    ``slice(m, None)``)."""
    B, n, d = x.shape
    idx = np.arange(n)[rows]
    m = len(idx)
    if k == 0:
        return np.zeros((B, m, 0))
    rel = np.concatenate(
        [x[:, None, :, :] - x[:, idx, None, :], v[:, None, :, :] - v[:, idx, None, :]], axis=-1
    )  # (B, m, n, 2d)
    d2 = np.einsum("bink,bink->bin", rel[..., :d], rel[..., :d])
    d2[:, np.arange(m), idx] = np.inf
    d2[d2 > radius * radius] = np.inf
    kk = min(k, n - 1)
    order = np.argsort(d2, axis=2, kind="stable")[:, :, :kk]  # (B, m, kk)
    flat = (order + (np.arange(B * m) * n).reshape(B, m, 1)).reshape(-1)
    mask = np.isfinite(d2.reshape(-1)[flat]).reshape(B, m, kk, 1)
    near = rel.reshape(B * m * n, 2 * d)[flat].reshape(B, m, kk, 2 * d)
    out = np.concatenate([near, np.ones((B, m, kk, 1))], axis=-1) * mask
    if kk < k:
        out = np.concatenate([out, np.zeros((B, m, k - kk, 2 * d + 1))], axis=2)
    return out.reshape(B, m, -1)

"""Per-sub-env infos of a batched step, shared by the SB3 vector envs.

:class:`~cplx_marl.envs.vector.FormationVecEnv` and
:class:`~cplx_marl.envs.random_formation.RandomFormationVecEnv` build the same info dicts
from a :class:`~cplx_marl.envs.batched.StepResult`; they live here so that neither vector env
module imports the other.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .batched import StepResult

#: ``infos="full"``: every sub-env's info holds its reward terms and the diagnostics each step;
#: ``"episode"``: only the end-of-episode entries (cheaper at large B).
INFO_MODES = ("full", "episode")


def step_infos(res: StepResult, group: str, k: int, full: bool) -> list[dict[str, Any]]:
    """Per-sub-env infos of one batched step (``k`` agents of ``group`` per formation):
    the reward terms and diagnostics if ``full``, else empty dicts."""
    if not full:
        return [{} for _ in range(res.t.shape[0] * k)]
    keys = list(res.terms[group])
    cols = [v.reshape(-1).tolist() for v in res.terms[group].values()]
    diag = res.diagnostics()
    keys += list(diag)
    cols += [np.repeat(v, k).tolist() for v in diag.values()]
    return [dict(zip(keys, vals, strict=True)) for vals in zip(*cols, strict=True)]

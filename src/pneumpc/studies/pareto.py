"""Non-dominated rows of a results table (all objectives minimised)."""

from __future__ import annotations

from typing import Sequence

import numpy as np
import pandas as pd

__all__ = ["pareto_mask"]


def pareto_mask(df: pd.DataFrame, objectives: Sequence[str], *,
                feasible: pd.Series | None = None) -> pd.Series:
    """Boolean mask of the rows on the Pareto front of ``objectives``.

    Only rows with ``status == "complete"``, not ``stalled``, with finite
    objective values (and ``feasible`` where given) take part; a row is on
    the front if no other such row is at least as good in every objective
    and strictly better in one. Exact duplicates are all kept.
    """
    ok = pd.Series(True, index=df.index)
    if "status" in df:
        ok &= df["status"] == "complete"
    if "stalled" in df:
        ok &= ~df["stalled"].astype(bool)
    if feasible is not None:
        ok &= feasible.astype(bool)
    vals = df[list(objectives)].to_numpy(dtype=float)
    ok &= np.all(np.isfinite(vals), axis=1)
    idx = np.flatnonzero(ok.to_numpy())
    front = np.zeros(len(df), dtype=bool)
    v = vals[idx]
    for a, i in enumerate(idx):
        le = np.all(v <= v[a], axis=1)
        lt = np.any(v < v[a], axis=1)
        front[i] = not np.any(le & lt)
    return pd.Series(front, index=df.index)

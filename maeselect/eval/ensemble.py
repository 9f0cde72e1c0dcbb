"""ACT's temporal ensembling of overlapping action chunks.

With ensembling the policy is queried at *every* control step (not once a chunk); each query
predicts a chunk ``a_{t:t+T-1}``, and the action executed at step t is the weighted mean of every
chunk's prediction for step t. ACT weighs the predictions ``w_i = exp(-k * i)`` with i = 0 the
*oldest* prediction still covering t, so older predictions count more and the executed motion is
smooth; k = 0.01 is ACT's value and k = 0 gives the plain mean.

Cost: T times more policy queries (and, in evaluation, one render of the asked camera(s) per
step instead of per chunk).

MAE-Select under ensembling: every query is a chunk boundary, so the view the selector picks for
"the next chunk" is the view rendered at the *next step*, and the camera may change every step.
We keep that (the policy's own choice, unmodified) rather than holding a view for T steps: the
selector was trained to pick the view for the observation that starts the following chunk, which
is exactly the next query here. ``views`` in the report then holds one entry per step.
"""

from __future__ import annotations

from collections import deque

import numpy as np

ACT_K = 0.01
"""ACT's ensembling coefficient."""


class TemporalEnsemble:
    """Averages overlapping chunk predictions, step by step.

    Args:
        k: weight coefficient, ``w_i = exp(-k * i)`` (i = 0 the oldest prediction). k >= 0.
    """

    def __init__(self, k: float = ACT_K):
        if not np.isfinite(k) or k < 0:
            raise ValueError(f"temporal ensemble coefficient k must be finite and >= 0; got {k}")
        self.k = float(k)
        self._chunks: deque[tuple[int, np.ndarray]] = deque()

    def reset(self) -> None:
        self._chunks.clear()

    def add(self, t: int, chunk: np.ndarray) -> None:
        """Record the chunk (T, A) predicted at step ``t`` (for steps t .. t+T-1)."""
        chunk = np.asarray(chunk, dtype=np.float64)
        if chunk.ndim != 2 or chunk.shape[0] == 0:
            raise ValueError(f"an action chunk must be (T, A) with T >= 1; got shape {chunk.shape}")
        if self._chunks and t <= self._chunks[-1][0]:
            raise ValueError(f"chunks must be added at increasing steps; got {t} after {self._chunks[-1][0]}")
        self._chunks.append((t, chunk))

    def action(self, t: int) -> np.ndarray:
        """The ensembled action (A,) for step ``t`` over every recorded chunk that covers t."""
        while self._chunks and self._chunks[0][0] + len(self._chunks[0][1]) <= t:
            self._chunks.popleft()  # no longer covers any step from t on
        preds = [chunk[t - start] for start, chunk in self._chunks if start <= t < start + len(chunk)]
        if not preds:
            raise ValueError(f"no recorded chunk covers step {t}")
        w = np.exp(-self.k * np.arange(len(preds)))  # oldest first, as in ACT
        return (w[:, None] * np.stack(preds)).sum(0) / w.sum()

"""The scripted expert behind :class:`maeselect.contract.Policy`: the test of the evaluation loop.

``reset(seed)`` plans the whole episode with ``task.expert_actions(seed)`` (on a task instance of
its own, so the evaluated simulation is never touched); ``act`` answers the plan's next chunk from
``obs.step``. It ignores the frames, so any camera set may be forced on it. Evaluated through
:func:`maeselect.eval.rollout.evaluate`, it must reproduce the expert's success rate seed by seed
(the same actions replayed from the same reset), which checks the loop's bookkeeping end to end.
"""

from __future__ import annotations

import numpy as np

from maeselect.contract import Observation, PolicyOutput
from maeselect.sim import registry


class ExpertPolicy:
    """The task's scripted expert as a closed-loop policy.

    Args:
        task_id: the task whose expert plans the actions.
        views: the camera(s) it asks for every chunk; default the task's ``default_cameras[:1]``
            (one camera, so renders count one frame a chunk).
        chunk_size: actions answered a query (default 100, capped by the episode length).
        image_size: render size of the asked frames.
    """

    method = "expert"
    selecting = False
    image_free = True
    """The actions do not depend on the frames: any camera set may be forced on it."""
    train_seeds: tuple[int, ...] = ()
    """The expert learnt from no demonstrations: no evaluation seed can overlap them."""

    def __init__(
        self, task_id: str, views: list[str] | None = None, chunk_size: int = 100, image_size: int = 32
    ):
        self._planner = registry.make(task_id)
        self.task = task_id
        self.cameras: list[str] = list(self._planner.cameras)
        self.views: list[str] = self._planner.check_cameras(views or list(self._planner.default_cameras[:1]))
        if chunk_size < 1:
            raise ValueError(f"chunk_size must be >= 1; got {chunk_size}")
        if image_size < 1:
            raise ValueError(f"image_size must be >= 1; got {image_size}")
        self.chunk_size = min(int(chunk_size), self._planner.episode_len)
        self.image_size = int(image_size)
        self.action_dim = self._planner.action_dim
        self.state_dim = self._planner.state_dim
        self._plan: np.ndarray | None = None

    def reset(self, seed: int) -> list[str]:
        self._plan = np.asarray(self._planner.expert_actions(seed), dtype=np.float64)
        return list(self.views)

    def chunk(self, step: int) -> np.ndarray:
        """The plan's actions (<= chunk_size, A) from control step ``step`` on."""
        if self._plan is None:
            raise RuntimeError("ExpertPolicy.act before reset(seed)")
        t = int(step)
        if not 0 <= t < len(self._plan):
            raise ValueError(f"step {t} is outside the expert's plan of {len(self._plan)} steps")
        return self._plan[t : t + self.chunk_size].copy()

    def act(self, obs: Observation) -> PolicyOutput:
        return PolicyOutput(actions=self.chunk(obs.step), next_views=list(self.views))

    def close(self) -> None:
        self._planner.close()

"""Small real policies for the evaluation tests (real objects behind the Policy protocol, no mocks).

They act with the task's scripted expert plan, so their episodes are meaningful, and differ in how
they choose views or misbehave.
"""

from __future__ import annotations

import numpy as np

from maeselect.contract import Observation, PolicyOutput
from maeselect.eval.expert_policy import ExpertPolicy


class RuleSelectPolicy(ExpertPolicy):
    """A view-selecting policy: the first camera at random from the seed (as MAE-Select), then a rule
    on the state picks one camera a chunk. It records the cameras it was given at each query and
    refuses observations that are not exactly the camera it asked for."""

    method = "rule/select"
    selecting = True
    image_free = False
    train_seeds = ()

    def __init__(self, task_id: str, chunk_size: int = 20, image_size: int = 32):
        super().__init__(task_id, chunk_size=chunk_size, image_size=image_size)
        self.views = None
        self.seen: list[list[str]] = []

    def reset(self, seed: int) -> list[str]:
        self._plan = np.asarray(self._planner.expert_actions(seed), dtype=np.float64)
        self._rng = np.random.default_rng(seed)
        self._asked = [self.cameras[int(self._rng.integers(len(self.cameras)))]]
        self.seen = []
        return list(self._asked)

    def act(self, obs: Observation) -> PolicyOutput:
        got = sorted(obs.images)
        if got != sorted(self._asked):
            raise AssertionError(f"asked for {self._asked}, was given {got}")
        for img in obs.images.values():
            assert img.shape == (self.image_size, self.image_size, 3) and img.dtype == np.uint8
        self.seen.append(got)
        actions = self.chunk(obs.step)
        # The rule: the state decides, with a random tie-break, so views change over the episode.
        k = (int(obs.qpos[0] > 0.0) + int(self._rng.integers(2))) % len(self.cameras)
        self._asked = [self.cameras[k]]
        return PolicyOutput(actions, list(self._asked))


class BadActionPolicy(ExpertPolicy):
    """The expert, except that on ``bad_seeds`` it answers ``value`` for every action from step
    ``at`` on (NaN or huge values: an unstable or failing simulation)."""

    def __init__(self, task_id: str, bad_seeds: set[int], value: float = float("nan"), at: int = 20, **kw):
        super().__init__(task_id, **kw)
        self.bad_seeds, self.value, self.at = set(bad_seeds), value, at

    def reset(self, seed: int) -> list[str]:
        self._seed = seed
        return super().reset(seed)

    def act(self, obs: Observation) -> PolicyOutput:
        out = super().act(obs)
        if self._seed in self.bad_seeds and obs.step >= self.at:
            out.actions[:] = self.value
        return out


class InterruptingPolicy(ExpertPolicy):
    """The expert, interrupted (KeyboardInterrupt, as Ctrl-C) when it starts episode ``stop_seed``."""

    def __init__(self, task_id: str, stop_seed: int, **kw):
        super().__init__(task_id, **kw)
        self.stop_seed = stop_seed
        self.resets: list[int] = []

    def reset(self, seed: int) -> list[str]:
        self.resets.append(seed)
        if seed == self.stop_seed:
            raise KeyboardInterrupt
        return super().reset(seed)


class StandIn:
    """Exposes the attributes a checkpoint policy has, for the compatibility checks only."""

    def __init__(self, **kw):
        self.task = "tiny"
        self.cameras = ["top", "side"]
        self.views = None
        self.selecting = True
        self.image_size = 32
        self.chunk_size = 20
        self.method = "mae/diffusion/select"
        self.__dict__.update(kw)

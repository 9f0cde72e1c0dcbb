"""Task registry: ``make(task_id)`` builds a task by its id. Adding a task is one file plus a line."""

from __future__ import annotations

import importlib

from maeselect.sim.base import Task, TaskError

# task id -> "module:Class"; modules are imported lazily so one broken task does not block others.
TASKS: dict[str, str] = {
    "insertion": "maeselect.sim.insertion:InsertionTask",
    "box_in_cabinet": "maeselect.sim.box_tasks:BoxInCabinetTask",
    "box_in_bin": "maeselect.sim.box_tasks:BoxInBinTask",
    "box_in_bin_disturbance": "maeselect.sim.box_tasks:BoxInBinDisturbanceTask",
    # Not the paper's: a screen hides the bin from `left`, so a camera switch has room (issue 18).
    "box_in_bin_screen": "maeselect.sim.box_tasks:BoxInBinScreenTask",
    # Not the paper's: the view-choice suite, a divider hides the box or the bin from half the
    # cameras (maeselect/sim/view_suite.py). peek_pick is the suite's task to tune on, the others judge.
    "peek_pick": "maeselect.sim.view_suite:PeekPickTask",
    "peek_bin": "maeselect.sim.view_suite:PeekBinTask",
    "peek_two_bins": "maeselect.sim.view_suite:PeekTwoBinsTask",
    # The paper's RLBench tasks as MuJoCo stand-ins (maeselect/sim/rlbench_tasks.py).
    "phone_on_base": "maeselect.sim.phone_on_base:PhoneOnBaseTask",
    "pick_up_cup": "maeselect.sim.pick_up_cup:PickUpCupTask",
    "take_umbrella": "maeselect.sim.take_umbrella:TakeUmbrellaTask",
    "unplug_charger": "maeselect.sim.unplug_charger:UnplugChargerTask",
}


def task_class(task_id: str) -> type[Task]:
    """The class of ``task_id``; raise :class:`TaskError` listing valid ids when unknown."""
    if task_id not in TASKS:
        raise TaskError(f"unknown task {task_id!r}; valid tasks: {sorted(TASKS)}")
    module, name = TASKS[task_id].split(":")
    return getattr(importlib.import_module(module), name)


def make(task_id: str) -> Task:
    """Build the task ``task_id``."""
    return task_class(task_id)()

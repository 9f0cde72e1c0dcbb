"""Build one ``bench/reproduce.py`` row at its CPU size, for the benchmarks that time training.

    .venv/bin/python -m bench cpu_rows --method mae_select --steps 10   # prints the cli.py fit command

A row here is exactly what ``reproduce.py`` trains (``configs/<task>_<method>.yaml`` +
``configs/cpu.yaml`` + the ``policy`` part of ``bench/repro_cpu.yaml`` + the ResNet / diffusion /
selector parts the row reads), built in-process through the project's Lightning CLI, on a few
freshly collected demonstrations. ``METHODS`` names the five methods of the profile; a benchmark
adds extra CLI overrides per entry (a variant is a list of ``--model.init_args...`` strings).
"""

from __future__ import annotations

import argparse
import os
import shlex
import warnings
from dataclasses import dataclass
from pathlib import Path

from bench import reproduce
from bench.paths import WORK

TASK = "box_in_bin"


@dataclass(frozen=True)
class Method:
    """One method of the profile: a ``reproduce.py`` config suffix and its label."""

    key: str
    label: str
    config: str
    args: tuple[str, ...] = ()


METHODS = (
    Method("dp", "DP", "dp"),
    Method("mae_diffusion", "MAE-Diffusion", "mae_diffusion"),
    # Stage two from the first step: the selector and both chunks run, as in the second half of a row.
    Method("mae_select", "MAE-Select", "mae_select", ("--model.init_args.stage_two_at=0",)),
    Method("act", "ACT", "act"),
    Method("mae_act", "MAE-ACT", "mae_act"),
)
BY_KEY = {m.key: m for m in METHODS}


def collect_demos(out: Path, episodes: int = 4, task: str = TASK) -> Path:
    """``episodes`` expert demonstrations at the CPU size's frame size, in ``out``."""
    from maeselect.sim.collect import collect

    s = reproduce.size(task)
    collect(
        task, out, episodes=episodes, image_size=s["collect_image_size"], seed=0, workers=1, progress=False
    )
    return out


def timing_fit(steps: int) -> list[str]:
    """Trainer overrides of a fit that only times ``steps`` training steps: one epoch cut to them, no
    validation, no logger, checkpoints, callbacks or summary (each would cost time inside the steps)."""
    return [
        "--trainer.logger=false",
        "--trainer.max_epochs=1",
        f"--trainer.limit_train_batches={steps}",
        "--trainer.limit_val_batches=0",
        "--trainer.num_sanity_val_steps=0",
        "--trainer.enable_checkpointing=false",
        "--trainer.callbacks=[]",
        "--trainer.enable_model_summary=false",
        "--trainer.enable_progress_bar=false",
    ]


def fit_args(
    method: Method,
    data_dir: Path,
    work: Path,
    steps: int,
    extra: tuple[str, ...] | list[str] = (),
    views: str = "both",
    task: str = TASK,
) -> list[str]:
    """``cli.py fit`` arguments (without ``python cli.py fit``) of ``method``'s row, cut to ``steps``
    training steps in one epoch, no validation, no logger; ``views``: ``both`` or one camera (fixed-view
    methods only)."""
    s = reproduce.size(task)
    work.mkdir(parents=True, exist_ok=True)
    reproduce.policy_overlay(work, s, write=True)
    cams = reproduce.task_cameras(task)
    if method.key == "mae_select":
        row_views = None
    elif views == "both":
        row_views = tuple(cams)
    elif views in cams:
        row_views = (views,)
    else:
        raise ValueError(f"views {views!r} is not 'both' or one of the cameras {cams} of {task}")
    row = reproduce.Row(method.key, "profile", method.config, method.label, row_views, method.args)
    # The row's own command (bench/fit.py through reproduce), then what a timing fit changes: later
    # options win in the Lightning CLI, so only the row's logger and episode count are taken out.
    cmd = reproduce.fit_args(task, row, work, s, "null")
    args = cmd[3:]  # drop python, cli.py, fit
    args = [a for a in args if not a.startswith(("--trainer.logger", "--data.init_args.episodes"))]
    return [
        *args,
        f"--data.init_args.data_dir={data_dir}",
        "--data.init_args.episodes=null",
        *timing_fit(steps),
        *extra,
    ]


def build(args: list[str], run: bool = False):
    """The Lightning CLI of ``args`` (``run=False``: instantiated only; ``cli.trainer.fit`` trains)."""
    from maeselect.train import build_cli

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore")
        return build_cli(args, run=run)


def fit(cli) -> None:
    """``trainer.fit`` of a built CLI, quietly (the fresh-MV-MAE and few-workers warnings)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore")
        cli.trainer.fit(cli.model, datamodule=cli.datamodule)


def threads(n: int) -> None:
    """Intra-op threads of this process (the CPU size runs on 1 or 2)."""
    import torch

    torch.set_num_threads(n)
    os.environ["OMP_NUM_THREADS"] = str(n)


def step_timer():
    """A Lightning callback that records the wall time at the end of every training step (``.ends``)."""
    import time

    import lightning as L

    class StepTimer(L.Callback):
        def __init__(self) -> None:
            self.ends: list[float] = []

        def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
            if pl_module.device.type == "cuda":
                import torch

                torch.cuda.synchronize(pl_module.device)  # the step's kernels, not only their launch
            self.ends.append(time.perf_counter())

        def samples_per_s(self, batch: int, warmup: int) -> float:
            """Samples/s over the steps after the first ``warmup`` (cache fill, allocator)."""
            ends = self.ends[warmup:]
            if len(ends) < 2:
                raise RuntimeError(f"{len(self.ends)} steps timed; need more than warmup + 1 = {warmup + 1}")
            return batch * (len(ends) - 1) / (ends[-1] - ends[0])

    return StepTimer()


def main(argv: list[str] | None = None) -> int:
    """Print the ``python cli.py fit`` command of one method's timing fit, as the tools build it."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--method", required=True, choices=list(BY_KEY), help="the row's method")
    p.add_argument("--views", default="both", help="'both' or one camera (fixed-view methods)")
    p.add_argument("--steps", type=int, default=10, help="training steps timed (default 10)")
    p.add_argument("--data", default=str(WORK / "cpu_rows" / "data"), help="demonstrations folder")
    p.add_argument("--work", default=str(WORK / "cpu_rows"), help="where the size overlay is written")
    p.add_argument("--task", default=TASK)
    a = p.parse_args(argv)
    try:
        args = fit_args(BY_KEY[a.method], Path(a.data), Path(a.work), a.steps, views=a.views, task=a.task)
    except ValueError as e:
        p.error(str(e))
    print(shlex.join(["python", "cli.py", "fit", *args]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

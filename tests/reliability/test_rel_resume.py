"""Resume (issue 8, item 1): a MAE-Select run killed in stage two and resumed from its last checkpoint
continues exactly as the uninterrupted run with the same seed: the same per-step losses and learning
rates, and at the end the same weights, EMA weights and optimiser state. Real Lightning loops on real
collected demonstrations; the kill is an exception raised inside the training loop (Lightning saves
nothing on it, so the last checkpoint is the end of the previous epoch)."""

from __future__ import annotations

import lightning as L
import pytest
import torch
from lightning.pytorch.callbacks import ModelCheckpoint
from rel_parts import TINY_MAE, StepLosses, datamodule, tiny_policy_module, trainer

EPOCHS, BATCHES = 4, 3  # stage two from epoch 2 (stage_two_at 0.5)
KILL_AT = 10  # the 11th optimiser step: in epoch 3, so last.ckpt is the end of epoch 2 (stage two)


class Killed(Exception):
    """Stands for the process dying: raised mid-epoch, after Lightning's last end-of-epoch save."""


class KillAt(L.Callback):
    def __init__(self, step: int):
        self.step = step

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        if trainer.global_step == self.step:
            raise Killed(f"killed at step {self.step}")


def fit(root, data_dir, callbacks=(), ckpt_path=None, seed=0, make=tiny_policy_module, **dm_kw):
    L.seed_everything(seed)
    losses = StepLosses(str(root))
    ckpt = ModelCheckpoint(dirpath=root / "ck", save_last=True, every_n_epochs=1, save_top_k=-1,
                           filename="{epoch}")
    t = trainer(root, EPOCHS, [losses, ckpt, *callbacks], limit_train_batches=BATCHES)
    module = make()
    try:
        t.fit(module, datamodule(data_dir, **dm_kw), ckpt_path=ckpt_path, weights_only=False)
    except Killed:
        pass
    return losses.steps, module, t


def assert_same_steps(got: list[dict], want: list[dict]) -> None:
    assert [s["step"] for s in got] == [s["step"] for s in want]
    for g, w in zip(got, want, strict=True):
        assert (g["epoch"], g["stage"]) == (w["epoch"], w["stage"]), g
        assert g["lr"] == pytest.approx(w["lr"], rel=1e-9, abs=1e-12), g
        assert g["loss"] == pytest.approx(w["loss"], rel=1e-5), (g, w)


def test_mae_select_killed_in_stage_two_resumes_as_if_never_stopped(bin40, tmp_path):
    full, full_module, full_trainer = fit(tmp_path / "full", bin40)
    assert [s["stage"] for s in full] == [1] * 6 + [2] * 6

    killed, _, _ = fit(tmp_path / "killed", bin40, [KillAt(KILL_AT)])
    assert len(killed) == KILL_AT
    assert_same_steps(killed, full[:KILL_AT])  # same seed, same steps up to the kill

    last = tmp_path / "killed" / "ck" / "last.ckpt"
    ckpt = torch.load(last, weights_only=False)
    assert ckpt["epoch"] == 2 and ckpt["global_step"] == 9
    assert int(ckpt["state_dict"]["stage"]) == 2 and ckpt["callbacks"]["SelectorStage"]["switched_at"] == 2
    assert bool(ckpt["state_dict"]["normalizer.fitted"]) and int(ckpt["state_dict"]["ema.num_updates"]) == 9
    assert ckpt["lr_schedulers"][0]["last_epoch"] == 9
    assert ckpt["ChunkDataModule"]["train_epoch"] == 3 and ckpt["ChunkDataModule"]["seed"] == 0

    resumed, module, resumed_trainer = fit(tmp_path / "resumed", bin40, ckpt_path=last)
    assert_same_steps(resumed, full[9:])  # epoch 3 again, from the same batches and random draws
    assert resumed_trainer.current_epoch == full_trainer.current_epoch == EPOCHS
    # Everything the run carries ends where the uninterrupted run's does: weights, EMA, normaliser.
    a, b = module.state_dict(), full_module.state_dict()
    assert a.keys() == b.keys()
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=1e-5, atol=1e-6, msg=k)
    opt_a = resumed_trainer.optimizers[0].state_dict()["state"]
    opt_b = full_trainer.optimizers[0].state_dict()["state"]
    for i in opt_b:
        for k in ("exp_avg", "exp_avg_sq", "step"):
            torch.testing.assert_close(opt_a[i][k], opt_b[i][k], rtol=1e-5, atol=1e-7)


def test_another_seed_gives_other_losses(bin40, tmp_path):
    """The comparison above can fail: the losses do depend on the seed (the RNG is what is restored)."""
    L.seed_everything(0)
    a, _, _ = fit(tmp_path / "a", bin40, [KillAt(2)], seed=0)
    b, _, _ = fit(tmp_path / "b", bin40, [KillAt(2)], seed=1)
    assert a[1]["loss"] != pytest.approx(b[1]["loss"], rel=1e-3)


def test_resumed_batches_and_crops_do_not_depend_on_workers(bin40):
    """The data side of resumption, with DataLoader workers: batches (order and random crops) are a
    function of (seed, epoch) only, so persistent workers and a resumed run's fresh ones agree."""

    def epoch_batches(dm, epochs: int) -> list[list[torch.Tensor]]:
        loader = dm.train_dataloader()
        out = []
        for _ in range(epochs):
            out.append([torch.cat([b["episode"][:, None], b["t"][:, None],
                                   b["images"].flatten(1)[:, ::97].long()], 1) for b in loader])
        return out

    def make(workers: int):
        dm = datamodule(bin40, num_workers=workers, batch_size=32)
        dm.prepare_data()
        dm.setup("fit")
        dm._seed = 7  # as seed_everything(7) would set it
        return dm

    with_workers = epoch_batches(make(2), 3)
    assert any(not torch.equal(x, y) for x, y in zip(with_workers[0], with_workers[1], strict=True))
    first = make(0)
    assert all(torch.equal(x, y) for x, y in zip(epoch_batches(first, 1)[0], with_workers[0], strict=True))
    saved = first.state_dict()
    assert saved["train_epoch"] == 1 and saved["seed"] == 7
    again = make(2)
    again.load_state_dict(saved)
    resumed = epoch_batches(again, 2)
    for got, want in zip(resumed, with_workers[1:], strict=True):
        assert len(got) == len(want) and all(torch.equal(x, y) for x, y in zip(got, want, strict=True))


def test_mv_mae_pretraining_resumes_exactly(bin40, tmp_path):
    """The same guarantee for the MV-MAE pretraining module (random masks from the global RNG)."""
    from maeselect.models.mvmae import MVMAE
    from maeselect.pretrain import MAEPretrainModule

    def make():
        mae = MVMAE(num_views=2, image_size=32, state_dim=7, **TINY_MAE)
        return MAEPretrainModule(mae, cameras=["top", "left"], warmup_epochs=0.5, image_log_every_n_epochs=0)

    full, _, _ = fit(tmp_path / "full", bin40, make=make, pairs=False)
    _, _, _ = fit(tmp_path / "killed", bin40, [KillAt(7)], make=make, pairs=False)
    resumed, _, _ = fit(tmp_path / "resumed", bin40, make=make, pairs=False,
                        ckpt_path=tmp_path / "killed" / "ck" / "last.ckpt")
    assert_same_steps(resumed, full[6:])


def test_random_state_round_trips_through_a_weights_only_checkpoint(tmp_path):
    """The data module's checkpoint entry restores torch's, numpy's and Python's global RNG (and loads
    with ``weights_only=True``, the safe default of torch.load)."""
    import random

    import numpy as np

    from maeselect.data.datamodule import _rng_states, _set_rng_states

    torch.manual_seed(3)
    np.random.seed(4)
    random.seed(5)
    torch.save(_rng_states(), tmp_path / "rng.pt")
    want = (torch.rand(3), np.random.rand(3), [random.random() for _ in range(3)])
    torch.rand(10), np.random.rand(10), random.random()  # the process moves on
    _set_rng_states(torch.load(tmp_path / "rng.pt", weights_only=True))
    got = (torch.rand(3), np.random.rand(3), [random.random() for _ in range(3)])
    assert torch.equal(got[0], want[0]) and np.array_equal(got[1], want[1]) and got[2] == want[2]

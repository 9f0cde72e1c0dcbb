"""bench/reproduce.py end to end at a toy size: real collection, MV-MAE pretraining, Lightning fits,
closed-loop evaluation, the results JSON (pooled over training seeds), resumption, BENCHMARKS.md and
the run logs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from bench import benchmarks, reproduce

TOY = {
    "episodes": 2,
    "collect_image_size": 40,
    "jobs": 2,
    "policy": {
        "trainer": {"max_epochs": 2, "limit_train_batches": 2, "limit_val_batches": 1},
        "model": {
            "init_args": {"resnet": {"out_dim": 16, "spatial": "softmax", "num_keypoints": 4, "stages": 2}}
        },
        "data": {"init_args": {"image_size": 40, "crop_size": 32, "chunk_size": 20, "batch_size": 4}},
    },
    "mae": {
        "trainer": {"max_epochs": 1, "limit_train_batches": 2, "limit_val_batches": 1},
        "model": {"init_args": {"mae": {"init_args": {"image_size": 32}}}},
        "data": {"init_args": {"image_size": 40, "crop_size": 32, "batch_size": 4}},
    },
    "resnet": {
        "diffusion": {"out_dim": 16, "spatial": "softmax", "num_keypoints": 4, "stages": 2},
        "act": {"out_dim": 16, "spatial": "tokens", "stages": 2},
    },
    "selector": {"hidden": 16, "heads": 2, "depth": 1},
    "diffusion": {"prediction_type": "sample"},
    "eval": {"episodes": 2, "seed": 100000},
}


# Each trains tiny real rows (20-100 s on 2 cores): variants of the first test's path, run by
# `make test-all`; `make test` keeps the first test, which trains, evaluates, resumes and reports.
SLOW = pytest.mark.slow


@pytest.fixture
def toy(tmp_path, monkeypatch):
    size = tmp_path / "size.yaml"
    size.write_text(yaml.safe_dump(TOY))
    results = tmp_path / "results"
    results.mkdir()
    monkeypatch.setattr(reproduce, "SIZE_FILE", size)
    monkeypatch.setattr(reproduce, "RESULTS", results)
    return tmp_path


def logs(toy: Path) -> str:
    """The generated run logs beside the toy results."""
    return (toy / "results" / "run_logs.md").read_text()


def run(toy: Path, *args: str) -> dict:
    assert reproduce.main(["--work", str(toy / "work"), "--benchmarks", str(toy / "B.md"), *args]) == 0
    return json.loads((toy / "results" / "repro_pick_up_cup.json").read_text())


def first_run(toy: Path) -> dict:
    """Trains, evaluates and reports the toy rows dp_front and mae_select once; their results."""
    res = run(toy, "--task", "pick_up_cup", "--rows", "dp_front,mae_select")
    rows = res["rows"]
    assert set(rows) == {"dp_front", "mae_select"} and res["cameras"] == ["front", "wrist"]
    for key, r in rows.items():
        assert r["n_episodes"] == 2 and 0 <= r["successes"] <= 2
        lo, hi = r["ci95"]
        assert 0 <= lo <= r["success_rate"] <= hi <= 1
        assert r["steps"] == 4 and r["epochs"] == 2  # 2 epochs of 2 batches: the whole budget ran
        assert r["train_wall_s"] > 0 and r["eval_wall_s"] > 0 and r["command"].startswith("python cli.py fit")
        assert r["val_action_l1"] > 0  # the last validation chunk L1, read from the row's CSV log
        assert (toy / "work" / "pick_up_cup" / "eval" / key / "eval.json").exists()
    # MAE-Select can see either camera: its chunk L1 on each is kept, since repro/ does not travel.
    assert set(rows["mae_select"]["val_action_l1_per_view"]) == {"front", "wrist"}
    assert "val_action_l1_per_view" not in rows["dp_front"]
    assert rows["dp_front"]["views"] == ["front"] and "views=[front]" in rows["dp_front"]["command"]
    assert '"spatial": "softmax"' in rows["dp_front"]["command"]  # the size's ResNet for diffusion rows
    for key in rows:  # and its decoder settings, for every diffusion row
        assert "--model.init_args.decoder.init_args.prediction_type=sample" in rows[key]["command"]
    # MAE rows load the stage-0 MV-MAE trained on the same demonstrations.
    assert "mae_ckpt=" in rows["mae_select"]["command"] and Path(res["mae"]["ckpt"]).exists()
    # MAE-Select chose one camera a chunk; its choices are filed by task phase (8 chunks x 2 episodes).
    sel = rows["mae_select"]
    assert sel["views"] == "select" and sum(sel["view_counts"]["overall"].values()) == 16
    assert sum(sum(c.values()) for c in sel["view_counts"]["per_stage"].values()) == 16
    # The pictures people look at leave the ignored repro/ folder for bench/results, whole.
    views_png = toy / "results" / "repro_pick_up_cup_mae_select_views.png"
    assert sel["views_png"].endswith(views_png.name) and views_png.read_bytes().startswith(b"\x89PNG")
    assert "views_png" not in rows["dp_front"]  # a fixed view has no choices to show
    grid = toy / "results" / "repro_pick_up_cup_mae_reconstruction.png"
    assert res["mae"]["reconstruction_png"].endswith(grid.name) and grid.read_bytes().startswith(b"\x89PNG")
    assert not list((toy / "results").glob("*.tmp"))

    md = (toy / "B.md").read_text()
    assert "## Table 1" in md and "| Diffusion Policy |" in md and "| MAE-Select |" in md
    assert md.index("| Diffusion Policy |") < md.index("| MAE-Select |")  # fixed views first, always
    assert "pick_up_cup front" in md and "views chosen per task phase" in logs(toy)
    assert f"| {rows['dp_front']['val_action_l1']:.4f} |" in logs(toy)
    # Each table has a twin, in the run logs, that shows how far every row got through the stages.
    assert "Stages reached, % of the episodes, Table 1" in logs(toy) and "(pick_up_cup: " in logs(toy)
    dp_stages = " / ".join(f"{100 * v:.0f}" for v in rows["dp_front"]["stage_fractions"].values())
    assert f"| Diffusion Policy | {dp_stages} |" in logs(toy)
    assert (toy / "results" / "repro_pick_up_cup_stages.png").stat().st_size > 0 and "_stages.png)" in md
    assert f"({views_png.name})" in logs(toy) and f"({grid})" in md
    # Trained once at the configs' seed: the row pools that one seed, with each episode's outcome.
    for r in rows.values():
        assert r["train_seeds"] == [0] and len(r["per_seed"]) == 1
        (one,) = r["per_seed"]
        assert (one["seed"], one["successes"], one["n_episodes"]) == (0, r["successes"], r["n_episodes"])
        assert len(one["outcomes"]) == 2 and sum(one["outcomes"]) == r["successes"]
        # and each episode's highest stage, which agrees with its success (the last stage).
        n_stages = len(r["stage_fractions"])
        assert len(one["stages"]) == 2 and all(0 <= k <= n_stages for k in one["stages"])
        assert [k == n_stages for k in one["stages"]] == one["outcomes"]
    assert len(md.splitlines()) <= benchmarks.MAX_LINES
    return res


def test_rows_train_evaluate_resume_and_report(toy, capsys):
    res = first_run(toy)
    rows = res["rows"]
    # Resume: finished rows with the same settings are not run again.
    again = run(toy, "--task", "pick_up_cup", "--rows", "dp_front,mae_select")
    assert again["rows"] == rows
    # A row stored before the val L1 columns existed gets them from its CSV log, without retraining.
    path = toy / "results" / "repro_pick_up_cup.json"
    stored = json.loads(path.read_text())
    del stored["rows"]["dp_front"]["val_action_l1"]
    del stored["rows"]["mae_select"]["val_action_l1_per_view"]
    path.write_text(json.dumps(stored))
    assert run(toy, "--task", "pick_up_cup", "--rows", "dp_front,mae_select")["rows"] == rows
    # Rows stored under either older digest are given the current one, not run again.
    for older in (0, 1):
        stored = json.loads(path.read_text())
        for r in stored["rows"].values():
            r["settings"] = sorted(reproduce.older_digests(r, stored["size"]))[older]
            assert not reproduce.row_is_current(r, stored["size"])
        path.write_text(json.dumps(stored))
        assert run(toy, "--task", "pick_up_cup", "--rows", "dp_front,mae_select")["rows"] == rows

    # Pretraining is not bitwise repeatable across machines: a row trained on another MV-MAE than
    # the task's now is flagged in the report, and the next call that names it trains it again on
    # this one. The ResNet row is kept.
    mae_sha = res["mae"]["ckpt_sha256"]
    assert mae_sha == reproduce.file_sha256(Path(res["mae"]["ckpt"])) == rows["mae_select"]["mae_ckpt_sha256"]
    stored = json.loads(path.read_text())
    stored["rows"]["mae_select"]["mae_ckpt_sha256"] = "0" * 16
    path.write_text(json.dumps(stored))
    assert reproduce.main(["--report", "--benchmarks", str(toy / "B.md")]) == 0
    assert f"(on MV-MAE 00000000, not the task's {mae_sha[:8]})" in logs(toy)
    assert f"sha256 {mae_sha[:8]}." in logs(toy)

    # What each part of the size touches, by digest (the slow test below reruns the rows).
    TOY2 = json.loads(json.dumps(TOY))
    TOY2["mae"]["trainer"]["max_epochs"] = 2
    TOY2["selector"]["depth"] = 2  # and the selector only MAE-Select
    assert reproduce.row_settings("mae_act", ("front",), TOY2) == reproduce.row_settings(
        "mae_act", ("front",), TOY2 | {"selector": {}}
    )
    assert reproduce.row_settings("mae_select", None, TOY2) != reproduce.row_settings(
        "mae_select", None, TOY2 | {"selector": {}}
    )
    # The diffusion decoder's settings and ResNet touch only the diffusion rows: Table 2 is kept.
    act = ("--config", "configs/decoders/act.yaml")
    TOY3 = json.loads(json.dumps(TOY2))
    TOY3["diffusion"] = {"prediction_type": "epsilon"}
    TOY3["resnet"]["diffusion"]["spatial"] = "tokens"
    act_rows = (("act", ("front",), ()), ("mae_act", ("front",), ()), ("mae_select", None, act))
    for method, views, args in act_rows:
        same = reproduce.row_settings(method, views, TOY2, args)
        assert reproduce.row_settings(method, views, TOY3, args) == same
    for method, views in (("dp", ("front",)), ("mae_diffusion", ("front",)), ("mae_select", None)):
        assert reproduce.row_settings(method, views, TOY3) != reproduce.row_settings(method, views, TOY2)


@SLOW
def test_flagged_rows_rerun_the_mvmae_travels_seeds_pool_and_a_changed_size_reruns(toy, capsys):
    res = first_run(toy)
    rows = res["rows"]
    path = toy / "results" / "repro_pick_up_cup.json"
    mae_sha = res["mae"]["ckpt_sha256"]
    stored = json.loads(path.read_text())
    stored["rows"]["mae_select"]["mae_ckpt_sha256"] = "0" * 16
    path.write_text(json.dumps(stored))
    capsys.readouterr()
    rerun = run(toy, "--task", "pick_up_cup", "--rows", "dp_front,mae_select")["rows"]
    assert f"the MV-MAE is now {mae_sha}; run again on it: mae_select\n" in capsys.readouterr().out
    assert rerun["mae_select"]["mae_ckpt_sha256"] == mae_sha and rerun["dp_front"] == rows["dp_front"]
    # The flag's own wording: the hand-written intro may name MV-MAEs too.
    assert ", not the task's " not in logs(toy)

    # Machines do not all collect the same demonstrations: each row records those it was trained
    # on; one trained on others is flagged, and the next call that names it trains it again here.
    data_sha = res["collect"]["data_sha256"]
    assert {r["data_sha256"] for r in rerun.values()} == {data_sha}
    stored = json.loads(path.read_text())
    stored["rows"]["dp_front"]["data_sha256"] = "1" * 16
    path.write_text(json.dumps(stored))
    assert reproduce.main(["--report", "--benchmarks", str(toy / "B.md")]) == 0
    assert f"(on demonstrations 11111111, not the task's {data_sha[:8]})" in logs(toy)
    capsys.readouterr()
    redone = run(toy, "--task", "pick_up_cup", "--rows", "dp_front,mae_select")["rows"]
    assert f"the demonstrations are now {data_sha}; run again on them: dp_front\n" in capsys.readouterr().out
    assert redone["dp_front"]["data_sha256"] == data_sha and redone["mae_select"] == rerun["mae_select"]
    assert ", not the task's " not in logs(toy)

    # The MV-MAE travels to another machine (here another work folder, which collects the same
    # demonstrations): its rows load those weights instead of pretraining anew.
    exported = toy / "mvmae" / "pick_up_cup.ckpt"
    base = ["--task", "pick_up_cup", "--benchmarks", str(toy / "B.md")]
    assert reproduce.main(["--work", str(toy / "work"), *base, "--export-mae", str(exported)]) == 0
    meta = json.loads(exported.with_suffix(".json").read_text())
    assert meta["ckpt_sha256"] == mae_sha == reproduce.file_sha256(exported)
    assert meta["data_sha256"] == res["collect"]["data_sha256"] and meta["settings"] == res["mae"]["settings"]
    assert meta["data_parts_sha256"] == res["collect"]["data_parts_sha256"]
    assert set(meta["data_parts_sha256"]) == {"physics", "images"}
    episodes = len(meta["final_qpos"])
    assert meta["final_qpos"] == reproduce.final_states(toy / "work" / "pick_up_cup" / "data", episodes)
    assert episodes == TOY["episodes"] and len(meta["final_qpos"][0]) > 0
    elsewhere = ["--work", str(toy / "work2"), *base, "--mae-ckpt", str(exported)]
    assert reproduce.main([*elsewhere, "--rows", "mae_diffusion_front"]) == 0
    moved = json.loads(path.read_text())
    assert moved["mae"]["imported_from"] == str(exported) and moved["mae"]["ckpt_sha256"] == mae_sha
    assert "final_qpos" not in moved["mae"]  # the states travel in the export record, not into results
    assert moved["rows"]["mae_diffusion_front"]["mae_ckpt_sha256"] == mae_sha
    assert not (toy / "work2" / "pick_up_cup" / "runs" / "mae_logs").exists()  # no stage 0 ran there
    # One pretrained with other settings, or on other demonstrations, is refused by name.
    for key, match in (("settings", "MV-MAE settings"), ("data_sha256", "demonstrations")):
        exported.with_suffix(".json").write_text(json.dumps({**meta, key: "other"}))
        with pytest.raises(SystemExit, match=f"--mae-ckpt .*pick_up_cup.ckpt.*{match}"):
            reproduce.main([*elsewhere, "--rows", "mae_diffusion_wrist"])
    # Demonstrations that differ in their images only (another machine's renderer) are told so.
    parts = {**meta["data_parts_sha256"], "images": "other"}
    other = {**meta, "data_sha256": "other", "data_parts_sha256": parts}
    exported.with_suffix(".json").write_text(json.dumps(other))
    with pytest.raises(
        SystemExit, match=r"they differ in: images; the episodes' last joint states are the same\)"
    ):
        reproduce.main([*elsewhere, "--rows", "mae_diffusion_wrist"])
    # Demonstrations whose simulation differs are told by how much their last states do.
    moved_qpos = [list(q) for q in meta["final_qpos"]]
    moved_qpos[-1][0] += 2.5e-4
    parts = {**meta["data_parts_sha256"], "physics": "other"}
    other = {**meta, "data_sha256": "other", "data_parts_sha256": parts, "final_qpos": moved_qpos}
    exported.with_suffix(".json").write_text(json.dumps(other))
    gap = r"differ in: physics; the episodes' last joint states differ by at most 0.00025\)"
    with pytest.raises(SystemExit, match=gap):
        reproduce.main([*elsewhere, "--rows", "mae_diffusion_wrist"])
    del moved["rows"]["mae_diffusion_front"]
    moved["mae"], moved["collect"] = res["mae"], res["collect"]  # back to the first work folder
    path.write_text(json.dumps(moved))

    # Training seeds: seed 0 is the stored run, seed 1 trains beside it; the row pools both, paired
    # on the same evaluation seeds.
    seeded = run(toy, "--task", "pick_up_cup", "--rows", "dp_front", "--train-seeds", "0,1")["rows"][
        "dp_front"
    ]
    assert seeded["train_seeds"] == [0, 1] and [p["seed"] for p in seeded["per_seed"]] == [0, 1]
    zero, one = seeded["per_seed"]
    assert (zero["successes"], zero["outcomes"]) == (
        redone["dp_front"]["successes"],
        redone["dp_front"]["per_seed"][0]["outcomes"],
    )
    assert seeded["successes"] == zero["successes"] + one["successes"] and seeded["n_episodes"] == 4
    assert len(one["outcomes"]) == 2 and (toy / "work" / "pick_up_cup" / "runs" / "dp_front.seed1").is_dir()
    assert any("--seed_everything=1" in r.get("command", "") for r in seeded["seed_runs"])
    again = run(toy, "--task", "pick_up_cup", "--rows", "dp_front", "--train-seeds", "0,1")["rows"][
        "dp_front"
    ]
    assert again == seeded  # each seed resumes: nothing trains twice
    stored = json.loads(path.read_text())
    stored["rows"]["dp_front"] = redone["dp_front"]  # back to one seed for what follows
    path.write_text(json.dumps(stored))

    # A changed size reruns the rows it touches.
    TOY2 = json.loads(json.dumps(TOY))
    TOY2["eval"]["episodes"] = 3
    reproduce.SIZE_FILE.write_text(yaml.safe_dump(TOY2))
    third = run(toy, "--task", "pick_up_cup", "--rows", "dp_front")
    assert third["rows"]["dp_front"]["n_episodes"] == 3
    # The collecting call's wall time is kept, not that of a later call that found the data there.
    assert third["collect"] == res["collect"] and not res["collect"]["already_present"]
    assert third["rows"]["mae_select"]["settings"] != third["rows"]["dp_front"]["settings"]
    assert "other settings" in logs(toy)  # a stale row is flagged, not mixed in

    # Longer MV-MAE pretraining touches only the MAE rows: the ResNet baseline is kept as it was.
    TOY2["mae"]["trainer"]["max_epochs"] = 2
    reproduce.SIZE_FILE.write_text(yaml.safe_dump(TOY2))
    fourth = run(toy, "--task", "pick_up_cup", "--rows", "dp_front")
    assert fourth["rows"]["dp_front"] == third["rows"]["dp_front"]
    assert fourth["mae"] == third["mae"]  # nothing to run, so stage 0 was not redone either


@SLOW
def test_two_calls_side_by_side_keep_both_rows(toy):
    """Two reproduce calls on one task (other --rows) at once: the second waits while the first
    collects, then both train, and neither's row is lost when the other writes the results file."""
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(2) as pool:
        calls = [
            pool.submit(run, toy, "--task", "pick_up_cup", "--rows", key) for key in ("dp_front", "dp_wrist")
        ]
        [c.result() for c in calls]
    stored = json.loads((toy / "results" / "repro_pick_up_cup.json").read_text())
    assert set(stored["rows"]) == {"dp_front", "dp_wrist"}
    assert stored["collect"]["collect_wall_s"] > 0 and not stored["collect"]["already_present"]
    assert "| Diffusion Policy | " in (toy / "B.md").read_text()


@SLOW
def test_an_interrupted_row_goes_on_from_its_last_epoch(toy, monkeypatch):
    """A row whose fit was cut after its first epoch (the machine went away), then cut again
    before it finished another, resumes from that epoch's last.ckpt on the next call with the
    same settings, in stage two where it is due, and says so in its record; its log holds both
    epochs once."""
    import csv

    import torch

    real, cuts = reproduce.run_logged, []

    def cut(cmd, log, cwd, threads):
        if log.name == "mae_select.fit.txt" and len(cuts) < 2:
            cuts.append(cmd)
            if len(cuts) == 1:  # the first fit finishes its first epoch (2 batches), then goes away
                real([*cmd, "--trainer.max_steps=2"], log, cwd, threads)
            raise RuntimeError("the machine went away")  # the second, before it finished an epoch
        return real(cmd, log, cwd, threads)

    monkeypatch.setattr(reproduce, "run_logged", cut)
    for _ in range(2):
        with pytest.raises(RuntimeError, match="went away"):
            run(toy, "--task", "pick_up_cup", "--rows", "mae_select")
    run_dir = toy / "work" / "pick_up_cup" / "runs" / "mae_select"
    assert (run_dir / reproduce.ATTEMPT).exists() and "--ckpt_path" in cuts[1]

    row = run(toy, "--task", "pick_up_cup", "--rows", "mae_select")["rows"]["mae_select"]
    assert "--ckpt_path" in (toy / "work" / "pick_up_cup" / "logs" / "mae_select.fit.txt").read_text()
    assert row["steps"] == 4 and row["epochs"] == 2  # the whole budget, not 2 + 4
    (part,) = row["resumed"]  # the attempt that finished no epoch is no part
    assert part["epochs_done"] == 1 and part["steps"] == 2 and 0 < part["train_s"] <= row["train_wall_s"]
    assert "--ckpt_path" not in row["command"]  # the command that reproduces the row
    (last,) = run_dir.rglob("last.ckpt")
    assert int(torch.load(last, map_location="cpu", weights_only=False)["state_dict"]["stage"]) == 2
    (log,) = run_dir.rglob("metrics.csv")
    with open(log, newline="") as f:
        val_epochs = [int(r["epoch"]) for r in csv.DictReader(f) if r.get("val/action_l1")]
    assert val_epochs == [0, 1] and not list(run_dir.rglob("metrics.part*.csv"))
    assert not (run_dir / reproduce.ATTEMPT).exists()

    # An attempt of other settings is not gone on from: a changed size starts the row over.
    (run_dir / reproduce.ATTEMPT).write_text(json.dumps({"settings": "other", "parts": []}))
    assert reproduce.resumable(run_dir, row["settings"]) is None
    # Nor is one that started on another MV-MAE; one that names none (older records) is.
    mae = row["mae_ckpt_sha256"]
    (run_dir / reproduce.ATTEMPT).write_text(json.dumps({"settings": row["settings"], "mae": "0" * 16}))
    assert reproduce.resumable(run_dir, row["settings"], mae) is None
    (run_dir / reproduce.ATTEMPT).write_text(json.dumps({"settings": row["settings"], "mae": mae}))
    assert reproduce.resumable(run_dir, row["settings"], mae) is not None
    (run_dir / reproduce.ATTEMPT).write_text(json.dumps({"settings": row["settings"]}))
    assert reproduce.resumable(run_dir, row["settings"], mae) is not None


@SLOW
def test_an_interrupted_mvmae_pretraining_goes_on_from_its_last_epoch(toy, monkeypatch):
    """Stage 0 cut after its first epoch, then cut again before another, goes on from that
    epoch's last.ckpt with the same settings and demonstrations, instead of pretraining anew; its
    record lists the part and its log holds both epochs once."""
    import csv

    mae_size = {**TOY["mae"], "trainer": {**TOY["mae"]["trainer"], "max_epochs": 2}}
    (toy / "size.yaml").write_text(yaml.safe_dump({**TOY, "mae": mae_size}))
    s = reproduce.size("pick_up_cup")
    work = toy / "work" / "pick_up_cup"
    data_sha = reproduce.collect("pick_up_cup", work, s, 2)["data_sha256"]
    real, cuts = reproduce.run_logged, []

    def cut(cmd, log, cwd, threads):
        if len(cuts) < 2:
            cuts.append(cmd)
            if len(cuts) == 1:  # the first fit finishes its first epoch (2 batches), then goes away
                real([*cmd, "--trainer.max_steps=2"], log, cwd, threads)
            raise RuntimeError("the machine went away")
        return real(cmd, log, cwd, threads)

    monkeypatch.setattr(reproduce, "run_logged", cut)
    for _ in range(2):
        with pytest.raises(RuntimeError, match="went away"):
            reproduce.pretrain("pick_up_cup", work, s, 2, data_sha=data_sha)
    assert "--ckpt_path" in cuts[1]
    mae = reproduce.pretrain("pick_up_cup", work, s, 2, data_sha=data_sha)
    (part,) = mae["resumed"]  # the attempt that finished no epoch is no part
    assert part["epochs_done"] == 1 and part["steps"] == 2 and 0 < part["train_s"] <= mae["train_wall_s"]
    assert "--ckpt_path" in (work / "logs" / "mae.txt").read_text()
    state = reproduce.torch_load(Path(mae["ckpt"]))
    assert state["epoch"] == 1 and state["global_step"] == 4  # the whole budget, not 2 + 4
    (log,) = (work / "runs" / "mae_logs").rglob("metrics.csv")
    with open(log, newline="") as f:
        val_epochs = [int(r["epoch"]) for r in csv.DictReader(f) if r.get("val/loss")]
    assert val_epochs == [0, 1] and not list(log.parent.glob("metrics.part*.csv"))
    assert not (Path(mae["ckpt"]).parent / reproduce.ATTEMPT).exists()
    assert json.loads((work / "logs" / "mae.json").read_text()) == mae
    assert mae["weights_sha256"] == reproduce.weights_sha256(Path(mae["ckpt"]))

    # Asked again on the same demonstrations, stage 0 is not run: the MV-MAE on disk is the answer.
    fits = len(cuts)
    assert reproduce.pretrain("pick_up_cup", work, s, 2, data_sha=data_sha) == mae and len(cuts) == fits
    # On a folder filled again with another collection, it is pretrained anew, from scratch.
    monkeypatch.setattr(reproduce, "run_logged", lambda *a: (cuts.append(a[0]), real(*a))[1])
    other = reproduce.pretrain("pick_up_cup", work, s, 2, data_sha="0" * 16)
    assert len(cuts) == fits + 1 and "--ckpt_path" not in cuts[-1]
    assert other["data_sha256"] == "0" * 16 and "resumed" not in other
    assert json.loads((work / "logs" / "mae.json").read_text()) == other


def test_the_weights_digest_ignores_what_else_a_checkpoint_stores(tmp_path):
    """Two checkpoints of the same weights whose stored hyperparameters differ (written by two
    commits) have two file digests and one weights digest; other weights have another."""
    import torch

    w = {"mae.w": torch.arange(6.0).reshape(2, 3)}
    paths = []
    for i, (hp, weights) in enumerate(((1, w), (2, w), (1, {"mae.w": w["mae.w"] + 1}))):
        paths.append(tmp_path / f"{i}.ckpt")
        torch.save({"state_dict": weights, "hyper_parameters": {"lr": hp}}, paths[-1])
    a, b, c = (reproduce.weights_sha256(p) for p in paths)
    assert reproduce.file_sha256(paths[0]) != reproduce.file_sha256(paths[1])
    assert a == b != c


def test_bad_task_and_rows_name_the_choices(toy):
    with pytest.raises(SystemExit, match="tasks: .*box_in_bin"):
        reproduce.main(["--task", "box_in_nowhere", "--work", str(toy / "w")])
    with pytest.raises(SystemExit, match="unknown --rows .*dp_top"):
        reproduce.main(["--task", "box_in_bin", "--rows", "dp_up", "--work", str(toy / "w")])
    with pytest.raises(SystemExit, match="unknown table 'table9'.*table1"):
        reproduce.main(["--task", "box_in_bin", "--tables", "table9", "--work", str(toy / "w")])


def test_plan_matches_the_paper_tables():
    p = reproduce.plan("box_in_cabinet", ["table1", "table3"])
    keys = [r.key for r in p.rows]
    assert keys[:7] == [
        "dp_top",
        "dp_left",
        "dp_both",
        "mae_diffusion_top",
        "mae_diffusion_left",
        "mae_diffusion_both",
        "mae_select",
    ]
    # Table 3 reuses Table 1's MAE-Diffusion runs instead of training them twice.
    assert keys[7:] == ["mae_encoder_top", "mae_encoder_left", "mae_encoder_both"]
    act = reproduce.plan("phone_on_base", ["table2"]).rows
    assert [r.column for r in act] == ["front", "wrist", "both"] * 2 + ["select"]
    assert act[-1].args == ("--config", "configs/decoders/act.yaml")


def test_a_per_task_setting_touches_only_that_tasks_rows(toy):
    extra = {"box_in_cabinet": {"policy": {"model": {"init_args": {"state_dropout": 0.5}}}}}
    reproduce.SIZE_FILE.write_text(yaml.safe_dump(TOY | {"per_task": extra}))
    cabinet, cup = reproduce.size("box_in_cabinet"), reproduce.size("pick_up_cup")
    assert cup == TOY  # the other tasks get the file without the section
    init = cabinet["policy"]["model"]["init_args"]
    assert init["state_dropout"] == 0.5 and init["resnet"] == TOY["policy"]["model"]["init_args"]["resnet"]
    assert cabinet["policy"]["trainer"] == TOY["policy"]["trainer"] and cabinet["mae"] == TOY["mae"]
    for method, views in (("dp", ("top",)), ("mae_select", None)):
        assert reproduce.row_settings(method, views, cabinet) != reproduce.row_settings(method, views, TOY)
    # and the row's training command reads it, through the task's policy overlay
    work = toy / "w" / "box_in_cabinet"
    work.mkdir(parents=True)
    overlay = reproduce.policy_overlay(work, cabinet, write=True)
    assert yaml.safe_load(overlay.read_text())["model"]["init_args"]["state_dropout"] == 0.5
    first = reproduce.plan("box_in_cabinet", ["table1"]).rows[0]
    assert str(overlay) in reproduce.fit_args("box_in_cabinet", first, work, cabinet, "null")
    # Another size's overlay (a longer budget) is another file: side by side, neither reads the other's.
    longer = json.loads(json.dumps(cabinet))
    longer["policy"]["trainer"]["max_epochs"] = 30
    assert reproduce.policy_overlay(work, longer, write=True) != overlay
    assert yaml.safe_load(overlay.read_text())["trainer"] == cabinet["policy"]["trainer"]


def test_seed_rows_are_their_twins_with_only_the_training_seed_changed():
    """A seed row must be the same configuration as the row it repeats, or its spread is not seed noise."""
    twins = {r.key: r for r in reproduce.plan("box_in_bin_disturbance", ["table1", "selection"]).rows}
    seeds = reproduce.plan("box_in_bin_disturbance", ["seeds"]).rows
    keys = (
        "mae_diffusion_top",
        "mae_diffusion_left",
        "mae_select_cf_all_per_view",
        "mae_select_cf_all_per_view_indep",
        "mae_select_cf_all_per_view_indep_s2",
        "mae_diffusion_top_pairs",
        "mae_diffusion_left_pairs",
    )
    assert [r.key for r in seeds] == [f"{k}_seed{n}" for n in (1, 2) for k in keys]
    for row in seeds:
        key, n = row.key.rsplit("_seed", 1)
        twin = twins[key]
        assert (row.method, row.views, row.column) == (twin.method, twin.views, twin.column)
        assert row.args == (*twin.args, f"--seed_everything={n}")


def test_plan_of_the_selection_and_fast_tables():
    keys = [r.key for r in reproduce.plan("box_in_bin", ["selection", "fast"]).rows]
    assert keys == [
        "mae_agnostic",
        "mae_agnostic_mark",
        "mae_agnostic_t",
        "mae_agnostic_heads",
        "mae_agnostic_heads_nomae",
        "mae_agnostic_heads_phi_top",
        "mae_agnostic_heads_phi_left",
        "mae_agnostic_per_view",
        "mae_select_cf",
        "mae_select_cf_heads",
        "mae_select_cf_per_view",
        "mae_select_cf_all_per_view",
        "mae_select_cf_all_per_view_l1",
        "mae_select_cf_all_per_view_noclip",
        "mae_select_cf_all_per_view_indep",
        "mae_select_cf_all_per_view_indep_s2",
        "mae_select_cf_all",
        "mae_select_ctx",
        "mae_diffusion_top_pairs",
        "mae_diffusion_left_pairs",
        "mae_diffusion_top_pairs_t",
        "mae_diffusion_left_pairs_t",
        "mae_diffusion_top_pairs_mae3",
        "mae_diffusion_left_pairs_mae3",
        "dp_select",
        "f_mae_diffusion_top",
        "f_mae_diffusion_left",
        "f_mae_agnostic",
        "f_mae_agnostic_mark",
        "f_mae_agnostic_t",
        "f_mae_agnostic_heads",
        "f_mae_select_cf",
        "f_mae_select_cf_heads",
        "f_mae_select_cf_all",
        "f_mae_select_ctx",
    ]
    rows = {r.key: r for r in reproduce.plan("box_in_bin", ["selection", "fast"]).rows}
    assert rows["mae_agnostic"].evals == ("top", "left")  # a view-agnostic policy is judged per camera
    assert "--model.init_args.stage_two_at=1.0" in rows["mae_agnostic"].args
    assert "--model.init_args.lambda1=0.0" in rows["mae_agnostic_t"].args and rows["mae_agnostic_t"].evals
    heads = "--model.init_args.decoder_per_view=true"
    assert heads in rows["mae_agnostic_heads"].args and rows["mae_agnostic_heads"].evals == ("top", "left")
    assert heads in rows["mae_select_cf_heads"].args and not rows["mae_select_cf_heads"].evals
    nomae = rows["mae_agnostic_heads_nomae"]
    assert heads in nomae.args and "--model.init_args.lambda2=0.0" in nomae.args and nomae.evals
    assert "f_mae_agnostic_heads_nomae" not in rows  # the frozen path has no L_MAE to leave out
    phi = rows["mae_agnostic_heads_phi_left"]
    assert heads in phi.args and "--model.init_args.phi_views=[left]" in phi.args and phi.evals
    assert "f_mae_agnostic_heads_phi_left" not in rows  # a frozen phi learns from no camera
    copies = "--model.init_args.phi_per_view=true"
    assert {heads, copies} <= set(rows["mae_agnostic_per_view"].args) and rows["mae_agnostic_per_view"].evals
    assert {heads, copies} <= set(rows["mae_select_cf_per_view"].args)
    assert "--model.init_args.objective=counterfactual" in rows["mae_select_cf_per_view"].args
    every = "--model.init_args.objective_args={train_views: all}"
    assert {heads, copies, every} <= set(rows["mae_select_cf_all_per_view"].args)
    l1 = rows["mae_select_cf_all_per_view_l1"].args
    assert l1 == (*rows["mae_select_cf_all_per_view"].args, "--model.init_args.lambda1=1.0")
    indep = rows["mae_select_cf_all_per_view_indep"].args
    assert indep == (
        *rows["mae_select_cf_all_per_view"].args,
        "--model.init_args.chunk_t_views=all",
        "--model.init_args.lambda2=0.5",
    )
    s2 = rows["mae_select_cf_all_per_view_indep_s2"].args
    assert s2 == (*indep, "--model.init_args.stage_two_at=0.0")
    pairs = rows["mae_diffusion_left_pairs"]  # Eq. 5's two chunks on one camera, no selector
    assert pairs.views == ("left",) and pairs.args == ("--data.init_args.pairs=true",)
    assert pairs.method == "mae_diffusion" and "f_mae_diffusion_left_pairs" not in rows
    # and the two rows that take the pairs apart: the sample index alone, and the loss weights
    assert rows["mae_diffusion_left_pairs_t"].args == (*pairs.args, "--model.init_args.lambda1=0.0")
    assert rows["mae_diffusion_left_pairs_mae3"].args == (*pairs.args, "--model.init_args.lambda2=3.0")
    assert rows["mae_diffusion_left_pairs_t"].views == ("left",)
    fixed_phi_copies = {f"f_mae_{k}_per_view" for k in ("agnostic", "select_cf", "select_cf_all")}
    assert not fixed_phi_copies & set(rows)
    assert set(reproduce.FAST) <= set(rows["f_mae_select_ctx"].args)
    assert not set(reproduce.FAST) & set(rows["mae_select_cf"].args)
    # DP-Select trains from its own config: the CPU ResNet and selector, and no MV-MAE.
    assert "f_dp_select" not in rows and rows["dp_select"].views is None
    s = reproduce.size("box_in_bin")
    args = reproduce.fit_args("box_in_bin", rows["dp_select"], Path("/tmp/w"), s, mae_ckpt="mae.ckpt")
    assert args[4].endswith("configs/box_in_bin_dp_select.yaml")
    assert not any("mae_ckpt" in a for a in args)
    assert "--model.init_args.resnet=" + json.dumps(s["resnet"]["diffusion"]) in args
    assert f"--model.init_args.selector.init_args.hidden={s['selector']['hidden']}" in args


@SLOW
def test_fast_view_agnostic_row_is_evaluated_on_each_camera(toy, capsys):
    res = run(toy, "--task", "pick_up_cup", "--tables", "fast", "--rows", "f_mae_agnostic")
    r = res["rows"]["f_mae_agnostic"]
    # The progress line gives each camera's score, not the first camera's alone.
    done = [line for line in capsys.readouterr().out.splitlines() if "done  f_mae_agnostic" in line]
    assert done and "front " in done[0] and "wrist " in done[0]
    assert "freeze_mae=true" in r["command"] and "context_cache=true" in r["command"]
    # The row names the MV-MAE it loaded, so rows on different pretrainings can be told apart.
    assert r["mae_ckpt_sha256"] == reproduce.file_sha256(Path(res["mae"]["ckpt"]))
    assert set(r["view_evals"]) == {"front", "wrist"}
    for cam, ev in r["view_evals"].items():
        assert ev["n_episodes"] == 2 and ev["stage_fractions"]
        report = json.loads(
            (toy / "work" / "pick_up_cup" / "eval" / f"f_mae_agnostic@{cam}" / "eval.json").read_text()
        )
        assert report["views"] == [cam] and report["successes"] == ev["successes"]
    md = (toy / "B.md").read_text()
    assert "## The frozen-MV-MAE fast path" in md and "| One policy for every view [frozen MV-MAE] |" in md


@SLOW
def test_equal_wall_clock_budget_reuses_trains_and_reports(toy):
    """A size file with a wall-clock budget: each row gets the epochs that fit at its own time per
    epoch in the equal-epoch results; a row whose epochs come out the same is reused, not retrained."""
    ref = run(toy, "--task", "pick_up_cup", "--rows", "dp_front,mae_select")["rows"]
    budget_file = toy / "budget.yaml"

    def budget(seconds: float, **more) -> None:
        budget_file.write_text(
            yaml.safe_dump(
                {
                    "base": "size.yaml",
                    "budget": {"wall_clock_s": seconds, "reference": str(toy / "results"), **more},
                    "subdir": "wallclock",
                }
            )
        )

    def call(*rows: str) -> dict:
        args = ["--size", str(budget_file), "--results", str(toy / "results" / "wallclock")]
        assert (
            reproduce.main(
                [
                    "--work",
                    str(toy / "work"),
                    "--benchmarks",
                    str(toy / "B.md"),
                    *args,
                    "--task",
                    "pick_up_cup",
                    "--rows",
                    ",".join(rows),
                ]
            )
            == 0
        )
        return json.loads((toy / "results" / "wallclock" / "repro_pick_up_cup.json").read_text())["rows"]

    budget(ref["dp_front"]["train_wall_s"])  # exactly what its 2 epochs took: the same run
    rows = call("dp_front")
    assert rows["dp_front"]["reused"] and rows["dp_front"]["epochs"] == 2
    assert rows["dp_front"]["successes"] == ref["dp_front"]["successes"]
    assert not (toy / "work" / "pick_up_cup" / "wallclock" / "runs" / "dp_front").exists()

    per_epoch = ref["mae_select"]["train_wall_s"] / 2
    budget(0.4 * per_epoch)  # under half an epoch of MAE-Select: still one whole epoch
    rows = call("mae_select")
    r = rows["mae_select"]
    assert not r.get("reused") and r["epochs"] == 1 and r["steps"] == 2 and r["budget_s"] == 0.4 * per_epoch
    assert "--trainer.max_epochs=1" in r["command"]
    assert (toy / "work" / "pick_up_cup" / "wallclock" / "runs" / "mae_select").is_dir()
    assert (toy / "work" / "pick_up_cup" / "eval" / "mae_select" / "eval.json").exists()  # the reference's
    # The report is built from the main results, with the budget folder as its own table.
    md = (toy / "B.md").read_text()
    assert "## Table 1" in md and "## pick_up_cup: equal training wall-clock" in md
    assert f"| `mae_select` | {benchmarks.pct(r)} | " in md and " | 1 |" in md
    # A row the reference never ran has no time per epoch: the error names it and the file.
    with pytest.raises(SystemExit, match=r"'dp_wrist'.*repro_pick_up_cup\.json"):
        call("dp_wrist")

    # time_from: the times per epoch of another task's rows, here one where dp_front's epoch took
    # twice as long. The same budget then buys it one epoch instead of two.
    other = json.loads((toy / "results" / "repro_pick_up_cup.json").read_text())
    other["task"] = "phone_on_base"
    other["rows"]["dp_front"]["train_wall_s"] *= 2
    other_file = toy / "results" / "repro_phone_on_base.json"
    other_file.write_text(json.dumps(other))
    budget(ref["dp_front"]["train_wall_s"], time_from="phone_on_base")
    r = call("dp_front")["dp_front"]
    assert not r.get("reused") and r["epochs"] == 1 and "--trainer.max_epochs=1" in r["command"]
    assert "time per epoch in `phone_on_base`'s equal-epoch table" in (toy / "B.md").read_text()
    # Its time carries over only where an epoch is the same work there: the same steps an epoch.
    other["rows"]["dp_front"]["steps"] *= 2
    other_file.write_text(json.dumps(other))
    with pytest.raises(SystemExit, match=r"time_from 'phone_on_base'.*'dp_front'.*steps an epoch"):
        call("dp_front")


@SLOW
def test_a_results_folder_of_another_size_gets_its_own_tables(toy):
    """Rows of another equal-epoch size (here 3 epochs) in a subfolder of the results get their own
    generated tables in BENCHMARKS.md, beside the main ones, so no hand-typed table stands for them."""
    more = toy / "more.yaml"
    more.write_text(
        yaml.safe_dump({"base": "size.yaml", "policy": {"trainer": {"max_epochs": 3}}, "subdir": "more"})
    )
    args = ["--work", str(toy / "work"), "--benchmarks", str(toy / "B.md"), "--task", "pick_up_cup"]
    assert (
        reproduce.main(
            [*args, "--rows", "dp_front", "--size", str(more), "--results", str(toy / "results" / "more")]
        )
        == 0
    )
    row = json.loads((toy / "results" / "more" / "repro_pick_up_cup.json").read_text())["rows"]["dp_front"]
    assert row["epochs"] == 3 and row["steps"] == 6
    md = (toy / "B.md").read_text()
    section = md[md.index("## pick_up_cup: 3 epochs a row (`bench/results/more/`)") :]
    assert f"| `dp_front` | {benchmarks.pct(row)} | " in section and " | 3 |" in section
    assert "## pick_up_cup: equal training wall-clock" not in md  # no budget, so no budget table


@SLOW
def test_another_camera_pair_has_its_own_demonstrations_rows_and_results(toy):
    """A size file's ``cameras`` trains every row on that pair, from demonstrations recorded with
    it, in a folder of its own; a results file of another pair is not mixed with it."""
    reproduce.SIZE_FILE.write_text(yaml.safe_dump(TOY | {"cameras": ["top", "wrist"]}))
    assert (
        reproduce.main(
            [
                "--task",
                "box_in_bin",
                "--rows",
                "dp_wrist",
                "--work",
                str(toy / "work"),
                "--benchmarks",
                str(toy / "B.md"),
            ]
        )
        == 0
    )
    stored = json.loads((toy / "results" / "repro_box_in_bin.json").read_text())
    assert stored["cameras"] == ["top", "wrist"]
    row = stored["rows"]["dp_wrist"]
    assert row["views"] == ["wrist"] and row["n_episodes"] == 2
    assert "--data.init_args.cameras=[top,wrist]" in row["command"]
    meta = json.loads((toy / "work" / "box_in_bin_top_wrist" / "data" / "meta.json").read_text())
    assert meta["cameras"] == ["top", "wrist"]
    assert not (toy / "work" / "box_in_bin").exists()  # the task's own pair's folder is untouched
    assert row["settings"] != reproduce.row_settings("dp", ("wrist",), TOY)
    # The task's own pair (top, left) may not write into this pair's table.
    reproduce.SIZE_FILE.write_text(yaml.safe_dump(TOY))
    with pytest.raises(SystemExit, match=r"holds rows on cameras \['top', 'wrist'\].*--results"):
        reproduce.main(["--task", "box_in_bin", "--rows", "dp_top", "--work", str(toy / "work")])
    reproduce.SIZE_FILE.write_text(yaml.safe_dump(TOY | {"cameras": ["top", "side"]}))
    with pytest.raises(SystemExit, match="cameras .*'side'.* of 'box_in_bin': top, left, wrist"):
        reproduce.main(["--task", "box_in_bin", "--rows", "dp_top", "--work", str(toy / "work")])


def test_the_demonstrations_digest_is_kept_and_follows_a_changed_episode(tmp_path):
    import time

    import h5py
    import numpy as np

    data = tmp_path / "data"
    data.mkdir()

    def write(i: int, value: float) -> None:
        time.sleep(0.05)  # file systems stamp modification times at a few ms granularity
        with h5py.File(data / f"episode_{i:06d}.hdf5", "w") as f:
            f["action"] = np.full((5, 3), value)
            f["observations/qpos"] = np.zeros((5, 3))

    for i in range(2):
        write(i, float(i))
    first = reproduce.data_digest(data, 2)
    assert (tmp_path / "logs" / "data_digest.json").exists()
    assert reproduce.data_digest(data, 2) == first
    write(1, 7.0)  # same shapes and size, other actions: the kept digest must not hide it
    changed = reproduce.data_digest(data, 2)
    assert changed != first
    write(1, 1.0)
    assert reproduce.data_digest(data, 2) == first
    assert reproduce.data_digest(data, 1) != first  # fewer episodes, another digest
    # The physics and images parts: a changed image changes only its part and the whole.
    before = reproduce.data_digests(data, 2)
    with h5py.File(data / "episode_000001.hdf5", "a") as f:
        f["observations/images/left"] = np.zeros((5, 2, 2, 3), np.uint8)
    time.sleep(0.05)
    (data / "episode_000001.hdf5").touch()
    after = reproduce.data_digests(data, 2)
    assert after["physics"] == before["physics"]
    assert after["images"] != before["images"] and after["all"] != before["all"]
    assert reproduce.data_digest(data, 2) == after["all"]

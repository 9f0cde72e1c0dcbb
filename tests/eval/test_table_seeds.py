"""``cli.py table`` pools a row's training seeds and compares two rows with a paired bootstrap.

The eval.json files are real: episodes rolled out in the tiny MuJoCo task by real policies behind
the Policy protocol, summarised and written by maeselect.eval (rollout, report). Each "training" is
a policy that fails on its own evaluation seeds, and ``train_seed`` is added as ``cli.py eval``
adds it (tests/eval/test_train_seed.py checks that part on a real checkpoint)."""

from __future__ import annotations

import json
import re

import pytest
from eval_policies import BadActionPolicy, RuleSelectPolicy

from maeselect.eval import evaluate, stats, table
from maeselect.eval.report import write_json

SEEDS = list(range(100000, 100008))


def write_eval(out, task, *, method, fail_on=(), train_seed=None, seeds=SEEDS, select=False):
    """A real evaluation into ``out``/eval.json; ``train_seed`` as cli.py eval records it (None: not)."""
    if select:
        policy = RuleSelectPolicy(task, chunk_size=20)
    else:
        policy = BadActionPolicy(task, bad_seeds=set(fail_on), views=["top"], chunk_size=20)
        policy.method = method
    report = evaluate(policy, task, seeds, out, progress=False, plot=False)
    if train_seed is not None:
        report["train_seed"] = train_seed
        write_json(out / "eval.json", report)
    return report


@pytest.fixture
def runs(tiny, tmp_path):
    """Diffusion Policy top trained with seeds 0, 1 and 2; a view-selecting row with seed 0."""
    made = {
        0: write_eval(
            tmp_path / "dp_s0", tiny, method="resnet/diffusion/top", fail_on=SEEDS[:2], train_seed=0
        ),
        1: write_eval(
            tmp_path / "dp_s1", tiny, method="resnet/diffusion/top", fail_on=SEEDS[1:6], train_seed=1
        ),
        2: write_eval(tmp_path / "dp_s2", tiny, method="resnet/diffusion/top", fail_on=(), train_seed=2),
        "sel": write_eval(tmp_path / "sel_s0", tiny, method="", select=True, train_seed=0),
    }
    return tmp_path, made


def test_a_row_pools_its_training_seeds(runs, capsys):
    root, made = runs
    ks = [made[s]["successes"] for s in (0, 1, 2)]
    assert len(set(ks)) == 3  # three trainings that differ (the tiny expert also fails seed % 4 == 3)
    assert table.main([str(root)]) == 0
    text = capsys.readouterr().out
    row = next(line for line in text.splitlines() if line.startswith("| Diffusion Policy"))
    k, n = sum(ks), 3 * len(SEEDS)
    lo, hi = stats.wilson(k, n)
    seeds = f"seeds 0: {ks[0]}/8, 1: {ks[1]}/8, 2: {ks[2]}/8"
    want = f"{100 * k / n:.0f}% [{100 * lo:.0f}, {100 * hi:.0f}] ({k}/{n}; {seeds})"
    assert want in row
    sel = next(line for line in text.splitlines() if line.startswith("| MAE-Select"))
    assert "seeds" not in sel  # one training: the cell reads as it always did
    assert "pools them" in text and "episodes per training" in text
    assert "record no training seed" not in text


def test_diff_of_two_rows_is_paired_by_evaluation_seed(runs, capsys):
    root, made = runs
    rc = table.main([str(root), "--diff", "MAE-Select", "diffusion policy/tiny/top", "--resamples", "2000"])
    assert rc == 0, capsys.readouterr().err
    line = capsys.readouterr().out.strip().splitlines()[-1]
    a = {0: [e["success"] for e in made["sel"]["episodes"]]}
    b = {s: [e["success"] for e in made[s]["episodes"]] for s in (0, 1, 2)}
    want = stats.paired_bootstrap_diff(a, b, n_resamples=2000)
    lo, hi = want["ci95"]
    assert line.startswith("MAE-Select/tiny/select minus Diffusion Policy/tiny/top: ")
    assert f"{100 * want['diff']:+.0f} points [{100 * lo:+.0f}, {100 * hi:+.0f}]" in line
    assert "1 and 3 training seed(s) and 8 evaluation seeds, 2000 resamples" in line


def test_diff_refuses_rows_on_other_evaluation_seeds(runs, tiny, capsys):
    root, _ = runs
    write_eval(root / "sel_late", tiny, method="", select=True, train_seed=1, seeds=[s + 50 for s in SEEDS])
    assert table.main([str(root), "--diff", "MAE-Select", "Diffusion Policy"]) == 2
    err = capsys.readouterr().err
    assert "evaluated on other seeds" in err and "same evaluation seeds" in err
    # Without --diff the same reports still pool into one table.
    assert table.main([str(root)]) == 0


def test_diff_names_the_results_it_can_compare(runs, capsys):
    root, _ = runs
    assert table.main([str(root), "--diff", "MAE-Select", "ACT"]) == 2
    err = capsys.readouterr().err
    assert (
        "'ACT' names no result" in err
        and "Diffusion Policy/tiny/top" in err
        and "MAE-Select/tiny/select" in err
    )


def test_reports_without_a_training_seed_are_counted_and_said(tiny, tmp_path, capsys):
    write_eval(tmp_path / "old", tiny, method="resnet/diffusion/top", fail_on=SEEDS[:3])
    write_eval(tmp_path / "new", tiny, method="resnet/diffusion/top", train_seed=4)
    assert table.main([str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert re.search(r"seeds 4: \d/8, \?: \d/8\)", text)
    assert "1 report(s) record no training seed" in text and str(tmp_path / "old" / "eval.json") in text
    # Two reports without a seed in one cell may be one training evaluated twice: refused.
    write_eval(tmp_path / "old2", tiny, method="resnet/diffusion/top")
    assert table.main([str(tmp_path)]) == 2
    assert "neither records its training seed" in capsys.readouterr().err


def test_one_training_seed_twice_is_refused(tiny, tmp_path, capsys):
    write_eval(tmp_path / "a", tiny, method="resnet/diffusion/top", train_seed=3)
    write_eval(tmp_path / "b", tiny, method="resnet/diffusion/top", fail_on=SEEDS[:1], train_seed=3)
    assert table.main([str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "two results for Diffusion Policy / tiny / top, both of training seed 3" in err


def test_a_report_without_episodes_cannot_be_paired(runs, capsys):
    root, _ = runs
    path = root / "sel_s0" / "eval.json"
    report = json.loads(path.read_text())
    del report["episodes"]
    write_json(path, report)
    assert table.main([str(root)]) == 0  # the table needs the counts only
    capsys.readouterr()
    assert table.main([str(root), "--diff", "MAE-Select", "Diffusion Policy"]) == 2
    assert "has no per-episode outcomes" in capsys.readouterr().err

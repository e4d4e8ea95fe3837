"""The runner of a comparison's pieces: one run at a time on each core, from a list."""

import datetime
import json
import sys
from pathlib import Path

import pytest

from benchmarks import pieces

# What one comparison call does to its folder, in the order it does it: record the task's data
# (where it is missing), train (``train.log``), finish (``rows.json``); and what the runner must
# never let happen: a second recording of a task's data while the first is under way.
FAKE_RUN = """
import json, sys, time
from pathlib import Path
out, task, model, seed, core = Path(sys.argv[1]), sys.argv[2], sys.argv[3], sys.argv[4], sys.argv[5]
data = out / "data" / task
recorded = not data.exists()
if recorded:
    (out / "data" / (task + ".partial")).mkdir(parents=True)
    time.sleep(0.5)
    (out / "data" / (task + ".partial")).rename(data)
run = out / "runs" / task / (model.replace(" ", "_") + "_seed" + seed)
run.mkdir(parents=True)
(run / "train.log").write_text("training")
with (out / "journal.jsonl").open("a") as f:
    f.write(json.dumps({"task": task, "model": model, "seed": int(seed), "core": int(core), "recorded": recorded}) + "\\n")
time.sleep(0.3)
if model == "Crash":
    sys.exit(3)
(run / "rows.json").write_text("[]")
"""


@pytest.fixture
def fake_runs(monkeypatch):
    def command(piece, core, comparison_args):
        out = pieces.option(comparison_args, "--output")
        return [sys.executable, "-c", FAKE_RUN, out, piece.task, piece.model, str(piece.seed), str(core)]

    monkeypatch.setattr(pieces, "comparison_command", command)
    monkeypatch.setattr(pieces, "POLL_S", 0.05)


def journal(out: Path) -> list[dict]:
    path = out / "journal.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []


def test_each_run_of_the_queue_runs_once_and_a_tasks_data_is_recorded_once(tmp_path, fake_runs, capsys):
    out = tmp_path / "out"
    (out / "runs" / "a" / "ACT_seed1").mkdir(parents=True)
    (out / "runs" / "a" / "ACT_seed1" / "rows.json").write_text("[]")  # finished in an earlier call
    (out / "runs" / "b" / "ACT_seed2").mkdir(parents=True)
    (out / "runs" / "b" / "ACT_seed2" / "restored.json").write_text("{}")  # from a published file
    queue = tmp_path / "queue.txt"
    queue.write_text(
        "# task | model | seed\na | PatchWAM | 0\na | Diffusion Policy | 0\na | ACT | 1\nb | PatchWAM | 0\n"
        "b | ACT | 2  # restored\na | ACT | 0\n"
    )
    pieces.main(
        ["--queue", str(queue), "--cores", "0", "1", "--", "--output", str(out), "--budget-minutes", "1"]
    )
    runs = journal(out)
    assert sorted((r["task"], r["model"], r["seed"]) for r in runs) == [
        ("a", "ACT", 0),
        ("a", "Diffusion Policy", 0),
        ("a", "PatchWAM", 0),
        ("b", "PatchWAM", 0),
    ]  # the finished run passed over, the others once each
    assert sorted(r["task"] for r in runs if r["recorded"]) == ["a", "b"]  # by one run each
    assert {r["core"] for r in runs} == {0, 1}
    printed = capsys.readouterr().out
    assert "a | ACT | 1: finished, passed over" in printed and "b | ACT | 2: finished, passed over" in printed
    assert (out / "pieces" / "a-Diffusion_Policy-0.log").exists()


def test_a_failed_run_stops_every_core_and_is_named(tmp_path, fake_runs):
    out = tmp_path / "out"
    queue = tmp_path / "queue.txt"
    queue.write_text("a | Crash | 0\na | PatchWAM | 0\na | ACT | 0\nb | ACT | 0\n")
    with pytest.raises(SystemExit, match=r"a \| Crash \| 0: exit 3, see .*a-Crash-0.log"):
        pieces.main(["--queue", str(queue), "--cores", "0", "--", "--output", str(out)])
    assert [r["model"] for r in journal(out)] == ["Crash"]  # nothing started after it


def test_no_run_starts_that_would_end_after_the_deadline_nor_once_stop_exists(tmp_path, fake_runs, capsys):
    out = tmp_path / "out"
    queue = tmp_path / "queue.txt"
    queue.write_text("a | PatchWAM | 0\n")
    soon = (datetime.datetime.now() + datetime.timedelta(minutes=2)).strftime("%H:%M")
    argv = ["--queue", str(queue), "--cores", "0", "--finish-by", soon, "--run-minutes", "20"]
    pieces.main([*argv, "--", "--output", str(out)])
    assert journal(out) == [] and "a run started now would end after" in capsys.readouterr().out
    (out / "STOP").parent.mkdir(parents=True, exist_ok=True)
    (out / "STOP").touch()
    pieces.main(["--queue", str(queue), "--cores", "0", "--", "--output", str(out)])
    assert journal(out) == [] and "STOP exists" in capsys.readouterr().out


def test_a_run_is_the_comparisons_call_for_its_line_pinned_to_its_core():
    piece = pieces.Piece("basketball-v3", "Diffusion Policy", 2)
    cmd = pieces.comparison_command(piece, 1, ["--output", "o", "--budget-minutes", "17"])
    assert cmd[:3] == ["taskset", "-c", "1"]
    assert cmd[cmd.index("-m") + 1] == "benchmarks.policy_comparison"
    assert cmd[-6:] == ["--tasks", "basketball-v3", "--models", "Diffusion Policy", "--seeds", "2"]
    assert cmd[cmd.index("--output") + 1] == "o"


def test_bad_queue_lines_and_arguments_are_refused_naming_the_fix(tmp_path):
    queue = tmp_path / "queue.txt"
    queue.write_text("a | PatchWAM | 0\na PatchWAM 0\n")
    with pytest.raises(
        SystemExit, match=r"queue.txt:2: 'a PatchWAM 0' is not a run: write TASK \| MODEL \| SEED"
    ):
        pieces.main(["--queue", str(queue), "--", "--output", str(tmp_path)])
    queue.write_text("a | PatchWAM | 0\n")
    with pytest.raises(SystemExit, match="--tasks comes from the queue's lines"):
        pieces.main(["--queue", str(queue), "--", "--output", str(tmp_path), "--tasks", "a"])
    with pytest.raises(SystemExit, match="its --output among them"):
        pieces.main(["--queue", str(queue), "--", "--budget-minutes", "17"])
    with pytest.raises(SystemExit, match="write a time of day as HH:MM"):
        pieces.main(["--queue", str(queue), "--finish-by", "2pm", "--", "--output", str(tmp_path)])


def test_the_tuned_tables_queue_lists_its_63_runs_each_once():
    from benchmarks.harness.peers import MODELS, TASKS

    queue = Path(__file__).parents[1] / "benchmarks" / "queues" / "policy_comparison_tuned.txt"
    runs = pieces.read_queue(queue)
    assert len(runs) == len(set(runs)) == 63
    assert set(runs) == {pieces.Piece(t, m, s) for t in TASKS for m in MODELS for s in (0, 1, 2)}

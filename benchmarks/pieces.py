"""Run a policy comparison in pieces: one run a call, one call at a time on each core, from a list.

    setsid nohup .venv/bin/python -m benchmarks.pieces --queue QUEUE --finish-by 14:00 --run-minutes 20 \\
        -- --output outputs/policy_comparison_tuned --settings benchmarks/results/tuning_sweep.json \\
        --budget-minutes 17 --eval-episodes 20 --world-model --restore benchmarks/results/policy_comparison_tuned.json &

``QUEUE`` is a text file, a run a line: ``TASK | MODEL | SEED`` (``#`` starts a comment), in the
order to run them. Each core of ``--cores`` takes the next line and runs
``benchmarks.policy_comparison ARGS --tasks TASK --models MODEL --seeds SEED`` pinned to that core
(``taskset``, ``OMP_NUM_THREADS=1``, ``MUJOCO_GL=egl``), its output in ``OUTPUT/pieces/``; the
comparison itself keeps to one kind of machine and reuses what is finished, so the same call on a
fresh clone (with ``--restore``) goes on where the last one stopped. A line whose run has finished
(its ``rows.json``, or ``restored.json`` from ``--restore``) is passed over. The first run of a task
records its data and fits its codec; a later run of the same task waits until that run's training
has started, so that no recording runs twice or shares a core with a training. No run starts that would not end by ``--finish-by`` (a
run's time: ``--run-minutes``), nor once ``OUTPUT/STOP`` exists; a run that fails stops every core
from starting another, naming its log (a refused host or a crash would fail the same way again).
"""

from __future__ import annotations

import argparse
import datetime
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import NamedTuple

from lerobot_patchwam.commands.runner import cli_env

from .harness.comparison_report import run_dir_of

POLL_S = 10.0


class Piece(NamedTuple):
    task: str
    model: str
    seed: int

    def __str__(self) -> str:
        return f"{self.task} | {self.model} | {self.seed}"


def read_queue(path: Path) -> list[Piece]:
    """The runs of ``path``, a ``TASK | MODEL | SEED`` a line; a clear error naming a bad line."""
    pieces = []
    for n, raw in enumerate(path.read_text().splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        fields = [f.strip() for f in line.split("|")]
        if len(fields) != 3 or not fields[2].isdigit():
            raise SystemExit(f"{path}:{n}: {raw.strip()!r} is not a run: write TASK | MODEL | SEED.")
        pieces.append(Piece(fields[0], fields[1], int(fields[2])))
    return pieces


def option(args: list[str], name: str) -> str | None:
    """The value of ``--name V`` or ``--name=V`` in ``args`` (the last one given), or None."""
    value = None
    for i, a in enumerate(args):
        if a == name and i + 1 < len(args):
            value = args[i + 1]
        elif a.startswith(name + "="):
            value = a.split("=", 1)[1]
    return value


def comparison_command(piece: Piece, core: int, comparison_args: list[str]) -> list[str]:
    """The call that makes one run, pinned to ``core``."""
    run = ["--tasks", piece.task, "--models", piece.model, "--seeds", str(piece.seed)]
    python = [sys.executable, "-m", "benchmarks.policy_comparison", *comparison_args, *run]
    return ["taskset", "-c", str(core), *python]


def deadline(finish_by: str | None, now: datetime.datetime) -> datetime.datetime | None:
    """``HH:MM`` as the next such time from ``now`` (today, or tomorrow if it has passed)."""
    if finish_by is None:
        return None
    try:
        at = datetime.datetime.combine(now.date(), datetime.time.fromisoformat(finish_by))
    except ValueError:
        raise SystemExit(f"--finish-by {finish_by!r}: write a time of day as HH:MM.") from None
    return at if at > now else at + datetime.timedelta(days=1)


class Pieces:
    """The queue and its cores: which runs are left, which task is being prepared, and whether to
    stop."""

    def __init__(self, queue: list[Piece], out: Path, comparison_args: list[str], args):
        self.left, self.out, self.comparison_args = list(queue), out, comparison_args
        self.run_s = 60 * args.run_minutes
        self.end = deadline(args.finish_by, datetime.datetime.now())
        self.lock = threading.Lock()
        self.preparing: dict[str, int] = {}  # task -> the core whose run records its data
        self.failed: list[str] = []
        self.env = {**cli_env(), "OMP_NUM_THREADS": "1"}  # one thread a core, whatever the caller set

    def say(self, core: int, text: str) -> None:
        print(f"{datetime.datetime.now():%H:%M:%S} core {core}: {text}", flush=True)

    def finished(self, piece: Piece) -> bool:
        """Its rows written, or reported from a published file (the comparison's ``--restore``)."""
        run = run_dir_of(self.out, piece.task, piece.model, piece.seed)
        return (run / "rows.json").exists() or (run / "restored.json").exists()

    def stopping(self) -> str | None:
        if self.failed:
            return f"a run failed ({self.failed[0]})"
        if (self.out / "STOP").exists():
            return f"{self.out / 'STOP'} exists"
        if self.end and datetime.datetime.now() + datetime.timedelta(seconds=self.run_s) > self.end:
            return f"a run started now would end after {self.end:%H:%M}"
        return None

    def take(self, core: int) -> Piece | None:
        with self.lock:
            while self.left and self.finished(self.left[0]):
                self.say(core, f"{self.left.pop(0)}: finished, passed over")
            if (why := self.stopping()) or not self.left:
                self.say(core, f"stops: {why or 'the queue is done'}")
                return None
            piece = self.left.pop(0)
            first = piece.task not in self.preparing
            self.preparing.setdefault(piece.task, core)
        if not first:
            self.wait_for_training(piece.task, core)
        return piece

    def wait_for_training(self, task: str, core: int) -> None:
        """Until a run of ``task`` trains (its data recorded, its codec fitted) or none prepares it."""
        while not any((self.out / "runs" / task).glob("*/train.log")):
            with self.lock:
                if task not in self.preparing:
                    return
            time.sleep(POLL_S)

    def run(self, core: int) -> None:
        while (piece := self.take(core)) and not self.failed:
            log = self.out / "pieces" / f"{piece.task}-{piece.model.replace(' ', '_')}-{piece.seed}.log"
            log.parent.mkdir(parents=True, exist_ok=True)
            self.say(core, f"starts {piece}")
            with log.open("w") as f:
                rc = subprocess.run(
                    comparison_command(piece, core, self.comparison_args),
                    stdout=f,
                    stderr=subprocess.STDOUT,
                    env=self.env,
                ).returncode
            with self.lock:
                if self.preparing.get(piece.task) == core:
                    del self.preparing[piece.task]
                if rc:
                    self.failed.append(f"{piece}: exit {rc}, see {log}")
            self.say(core, f"ends {piece}: exit {rc}")


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    split = argv.index("--") if "--" in argv else len(argv)
    ours, comparison_args = argv[:split], argv[split + 1 :]
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--queue", type=Path, required=True, help="runs, a 'TASK | MODEL | SEED' a line")
    p.add_argument("--cores", type=int, nargs="+", default=[0, 1], help="one run at a time on each")
    p.add_argument("--finish-by", default=None, help="HH:MM: start no run that would end later")
    p.add_argument("--run-minutes", type=float, default=25.0, help="one run's time, evaluation included")
    args = p.parse_args(ours)
    out = option(comparison_args, "--output")
    if out is None:
        raise SystemExit("Give the comparison's arguments after --, its --output among them.")
    for flag in ("--tasks", "--models", "--seeds"):
        if option(comparison_args, flag) is not None:
            raise SystemExit(
                f"{flag} comes from the queue's lines: leave it out of the comparison's arguments."
            )
    pieces = Pieces(read_queue(args.queue), Path(out), comparison_args, args)
    cores = [threading.Thread(target=pieces.run, args=(c,)) for c in args.cores]
    for t in cores:
        t.start()
    for t in cores:
        t.join()
    if pieces.failed:
        raise SystemExit("Stopped: " + "; ".join(pieces.failed))


if __name__ == "__main__":
    main()

"""Training for a wall-clock budget: ``lerobot-train`` has a step limit but no time limit.

``train_for`` runs the command (with a large ``--steps`` and a ``--save_freq``), watches its
``checkpoints/last`` link, and stops the whole process group when the budget is spent. The model it
reports is the last *complete* checkpoint: LeRobot points ``last`` at a checkpoint only once it is
written, so a checkpoint cut off by the stop is never used (and is deleted). Earlier checkpoints
are deleted as newer ones arrive, except the last one saved before each ``marks_s`` time (the
learning curve's points): at most one checkpoint per mark stays on disk.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import threading
import time
from contextlib import contextmanager
from pathlib import Path

from lerobot_patchwam.commands.runner import own_tmp_env

from .machine import cpu_jiffies, machine, steal_share
from .peers import train_command


def train_for(
    args: list[str],
    log_file: Path,
    checkpoints: Path,
    budget_s: float,
    marks_s: tuple[float, ...] = (),
    poll_s: float = 1.0,
    grace_s: float = 30.0,
) -> dict:
    """Run ``args`` for at most ``budget_s`` seconds (from its start, set-up included), then stop it.

    Returns ``{"stopped": bool, "wall_s": float, "checkpoints": [{"step", "elapsed_s", "path"}]}``,
    the kept checkpoints oldest first (the last is the model); raises naming the log if the command
    fails or stops with no checkpoint saved."""
    log_file.parent.mkdir(parents=True, exist_ok=True)
    seen: list[dict] = []
    start = time.monotonic()

    def note() -> None:
        last = checkpoints / "last"
        target = last.resolve() if last.is_symlink() else None
        if target is None or not target.exists() or (seen and seen[-1]["path"] == str(target)):
            return
        seen.append({"step": int(target.name), "elapsed_s": time.monotonic() - start, "path": str(target)})
        if len(seen) > 1:
            prev, new = seen[-2], seen[-1]
            if not any(prev["elapsed_s"] <= m < new["elapsed_s"] for m in marks_s):
                shutil.rmtree(prev["path"], ignore_errors=True)
                seen.remove(prev)

    with open(log_file, "w") as f, own_tmp_env() as env, _terminated_as_exit():
        # its own session, so that the stop reaches the data-loader workers too
        proc = subprocess.Popen(args, stdout=f, stderr=subprocess.STDOUT, env=env, start_new_session=True)
        stopped = False
        try:
            while proc.poll() is None:
                note()
                if time.monotonic() - start >= budget_s:
                    stopped = True
                    _stop(proc, grace_s)
                    break
                time.sleep(poll_s)
        finally:
            if proc.poll() is None:  # interrupted: leave nothing running
                _stop(proc, grace_s)
        wall_s = time.monotonic() - start
    note()  # a checkpoint finished since the last look
    if proc.returncode != 0 and not stopped:
        raise RuntimeError(
            f"`{args[0]}` failed (exit {proc.returncode}); its output is in {log_file}:\n"
            f"{log_file.read_text()[-3000:]}"
        )
    kept = {Path(c["path"]).name for c in seen}
    for d in checkpoints.iterdir() if checkpoints.exists() else ():
        if d.name != "last" and d.name not in kept:
            shutil.rmtree(d, ignore_errors=True)  # cut off by the stop, or superseded
    if not seen:
        raise RuntimeError(
            f"`{args[0]}` saved no checkpoint in {budget_s:.0f} s; lower its save frequency. "
            f"Its output is in {log_file}."
        )
    return {"stopped": stopped, "wall_s": wall_s, "checkpoints": seen}


@contextmanager
def _terminated_as_exit():
    """While the command runs, SIGTERM (``kill``, a session's end) raises ``SystemExit`` in this
    process, so that the ``finally`` that stops the command runs: by default SIGTERM ends Python at
    once and the command, in a session of its own, would train on. Only the main thread can set it."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def leave(signum, frame):
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, leave)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _stop(proc: subprocess.Popen, grace_s: float) -> None:
    """SIGTERM to the command's process group, SIGKILL after ``grace_s``."""
    for sig, wait in ((signal.SIGTERM, grace_s), (signal.SIGKILL, None)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=wait)
            return
        except subprocess.TimeoutExpired:
            continue


def saved_parameters(ckpt: Path) -> int:
    """Parameters in the checkpoint's ``model.safetensors`` (PatchWAM's frozen codecs are not saved)."""
    from safetensors import safe_open

    with safe_open(ckpt / "model.safetensors", "pt") as f:
        return sum(math.prod(f.get_slice(k).get_shape()) for k in f.keys())  # noqa: SIM118


def train(model: str, data: Path, codec: Path | None, run_dir: Path, seed: int, args, **options) -> dict:
    """Train once for the budget (or read back the finished training) -> ``training.json``;
    ``options``: ``harness.peers.train_command``'s (``pretrained``, ``task``)."""
    done = run_dir / "training.json"
    if done.exists():
        return json.loads(done.read_text())
    shutil.rmtree(run_dir / "train", ignore_errors=True)  # a stopped training starts again
    budget_s = 60 * args.budget_minutes
    every = 60 * args.eval_every_minutes if args.eval_every_minutes else None
    marks = tuple(every * k for k in range(1, math.ceil(budget_s / every))) if every else ()
    print(f"Training {model} (seed {seed}) on {data.name} for {args.budget_minutes} min", flush=True)
    command = train_command(model, data, codec, run_dir, seed, args, **options)
    ticks = cpu_jiffies()
    result = train_for(
        command,
        run_dir / "train.log",
        run_dir / "train" / "checkpoints",
        budget_s,
        marks,
    )
    final = Path(result["checkpoints"][-1]["path"]) / "pretrained_model"
    result |= {"updates": result["checkpoints"][-1]["step"], "parameters": saved_parameters(final)}
    result |= {"command": [Path(command[0]).name, *command[1:]], "machine": machine()}
    result["machine"]["steal_share"] = steal_share(ticks, cpu_jiffies())  # during the training
    done.write_text(json.dumps(result, indent=2))
    return result

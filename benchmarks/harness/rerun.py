"""The rerun rule's record: a finished run that the rule sends back is listed, with its reason and
what it had scored, in its folder's ``redo.json`` before it is removed, so a table says every redo
and a reader sees what each replaced."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

LOG = "redo.json"


def redo(out: Path, run: str, done: str, reason: str, summary) -> None:
    """Removes the finished run ``out/runs/RUN`` (finished: it holds ``done``) so that its benchmark
    runs it again, after appending ``run``, ``reason`` and ``summary(record)`` (what the run had
    scored, from its ``done`` file) to ``out/redo.json``. Refused without a reason or a finished run."""
    run_dir = out / "runs" / run
    if not (run_dir / done).exists():
        raise SystemExit(f"--redo {run}: no finished run at {run_dir}.")
    if not reason:
        raise SystemExit(
            "--redo needs --reason: the rerun rule lists every redo with why (crashed, shared its core, "
            "host speed)."
        )
    entries = redone(out)
    entries.append({"run": run, "reason": reason, **summary(json.loads((run_dir / done).read_text()))})
    (out / LOG).write_text(json.dumps(entries, indent=2))
    shutil.rmtree(run_dir)


def redone(out: Path) -> list[dict]:
    """The redo log of ``out`` (empty where nothing was redone)."""
    log = out / LOG
    return json.loads(log.read_text()) if log.exists() else []


def redo_line(entries: list[dict]) -> str:
    """The tables' last line: every redo with its reason."""
    return f"Redone: {'; '.join(f'{e["run"]} ({e["reason"]})' for e in entries) if entries else 'none'}."


def restore_log(out: Path, entries: list[dict]) -> None:
    """A published table's redo log written as ``out``'s, where ``out`` has none yet (``--restore``)."""
    if entries and not (out / LOG).exists():
        (out / LOG).write_text(json.dumps(entries, indent=2))

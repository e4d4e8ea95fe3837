"""Running the LeRobot and package CLIs from other commands, each with its output in a log file."""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path


def bin_path(name: str) -> str:
    """A console script of this Python environment (``lerobot-train``, ``patchwam-record``, ...)."""
    return str(Path(sys.executable).parent / name)


def cli_env() -> dict[str, str]:
    """The environment CPU runs want: one BLAS thread unless set, off-screen MuJoCo unless set."""
    return {
        **os.environ,
        "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1"),
        "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
    }


@contextmanager
def own_tmp_env() -> Iterator[dict[str, str]]:
    """``cli_env`` with a temporary folder of the command's own (``TMPDIR``), removed when it ends.

    LeRobot leaves a file in the temporary folder for every config it loads (``lerobot-train`` and
    ``lerobot-eval`` write it with ``NamedTemporaryFile(delete=False)``), and a stopped training
    leaves its data workers' ``pymp-*`` folders: a benchmark of a few hundred runs would leave
    thousands in ``/tmp``."""
    with tempfile.TemporaryDirectory(prefix="lerobot-run-") as tmp:
        yield {**cli_env(), "TMPDIR": tmp}


@contextmanager
def own_process_tmp() -> Iterator[str]:
    """This process's temporary folder (``TMPDIR`` and ``tempfile.tempdir``) set to one of its own for
    the block, removed at its end, then set back; usable as a decorator of a command's ``main``.

    LeRobot's ``PreTrainedConfig.from_pretrained`` leaves a file in the temporary folder for every
    config it loads in-process (``NamedTemporaryFile(delete=False)``, never removed): a benchmark that
    loads a checkpoint per run (to time a chunk, to score future frames) would leave one or more a run.
    The setting is process-wide, so this is for a command's main thread, not for a library call that
    another thread could overlap."""
    before = os.environ.get("TMPDIR"), tempfile.tempdir
    with tempfile.TemporaryDirectory(prefix="patchwam-run-") as tmp:
        os.environ["TMPDIR"] = tempfile.tempdir = tmp
        try:
            yield tmp
        finally:
            if before[0] is None:
                os.environ.pop("TMPDIR", None)
            else:
                os.environ["TMPDIR"] = before[0]
            tempfile.tempdir = before[1]


def run_logged(args: list[str], log_file: Path, on_line: Callable[[str], None] | None = None) -> str:
    """Run ``args`` with stdout and stderr in ``log_file``; return the output, or raise naming the log.

    ``on_line`` sees each line of output as it comes (for a progress line on the terminal).
    """
    log_file.parent.mkdir(parents=True, exist_ok=True)
    with open(log_file, "w") as f, own_tmp_env() as env:
        proc = subprocess.Popen(
            args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, text=True, bufsize=1
        )
        for line in proc.stdout:
            f.write(line)
            if on_line is not None:
                on_line(line)
        returncode = proc.wait()
    out = log_file.read_text()
    if returncode != 0:
        raise RuntimeError(
            f"`{shlex.join(args[:1])}` failed (exit {returncode}); its output is in {log_file}:\n{out[-3000:]}"
        )
    return out


def eval_command(
    checkpoint: Path | str,
    task: str,
    image_size: int,
    episode_length: int,
    n_episodes: int,
    seed: int,
    output_dir: Path | str,
    env_type: str = "patchwam_metaworld",
    batch_size: int | None = None,
    outcomes_path: Path | str | None = None,
    cameras: str = "",
) -> list[str]:
    """The ``lerobot-eval`` command of a saved policy on one of the package's simulated tasks:
    ``n_episodes`` in batches of ``batch_size`` (default: all in one), seeds ``seed``, +1, ..., square
    ``image_size`` frames, synchronous envs on the CPU; ``outcomes_path``: where the env writes each
    episode's grasp and lift (``--env.outcomes_path``); ``cameras``: the env's cameras
    (``--env.cameras``, default its one).

    On LeRobot's ``libero`` env (``task`` ``SUITE/N``) the scene of each episode is drawn by LIBERO's
    placement sampler from its seed (``--env.init_states=false``), as the recorder draws its scenes:
    LeRobot ties LIBERO's 50 fixed initial states to an env's index in its batch, not to the seed, so
    every call would replay the same first states and no range of them could be kept apart for a
    table."""
    if env_type == "libero":
        from ..sim.libero_expert import parse_task

        suite, task_id = parse_task(task)
        env = ["--env.task=" + suite, f"--env.task_ids=[{task_id}]", "--env.init_states=false"]
    else:
        env = [f"--env.task={task}"]
        env += [f"--env.outcomes_path={outcomes_path}"] if outcomes_path else []
        env += [f"--env.cameras={cameras}"] if cameras else []
    return [
        bin_path("lerobot-eval"),
        f"--policy.path={checkpoint}",
        f"--env.type={env_type}",
        *env,
        f"--env.observation_height={image_size}",
        f"--env.observation_width={image_size}",
        f"--env.episode_length={episode_length}",
        f"--eval.n_episodes={n_episodes}",
        f"--eval.batch_size={batch_size or n_episodes}",
        "--eval.use_async_envs=false",
        f"--seed={seed}",
        "--policy.device=cpu",
        f"--output_dir={output_dir}",
    ]

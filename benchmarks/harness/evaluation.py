"""Evaluating checkpoints with ``lerobot-eval`` in resumable blocks of seeds, and reading the results back."""

from __future__ import annotations

import json
import math
import re
import shutil
import statistics
import time
from argparse import Namespace
from pathlib import Path

from lerobot_patchwam.commands.runner import eval_command
from lerobot_patchwam.commands.runner import run_logged as run
from lerobot_patchwam.sim.baselines import zero_action_success
from lerobot_patchwam.sim.outcomes import read_outcomes
from lerobot_patchwam.sim.tasks import is_libero

EVAL_BLOCK = 10  # episodes per lerobot-eval call; block k runs seeds 1000 + 10k onwards
OUTCOMES = "outcomes.jsonl"  # each episode's grasp and lift, written by the env (sim/outcomes.py)


def evaluate(
    ckpt: Path, out: Path, args, n_episodes: int, extra: tuple[str, ...] = (), first_seed: int = 1000
) -> float:
    """Success rate of a checkpoint over ``n_episodes`` episodes with seeds ``first_seed``, +1, ...
    on ``args.task`` of ``args.env_type`` (default ``patchwam_metaworld``) (``extra``: more
    ``lerobot-eval`` flags, e.g. policy or env overrides).

    Episodes run in blocks of ``EVAL_BLOCK`` consecutive seeds, each in its own folder; a block
    already evaluated is read back, so raising ``--eval-episodes`` later runs only the new ones."""
    successes = 0.0
    for start in range(0, n_episodes, EVAL_BLOCK):
        n = min(EVAL_BLOCK, n_episodes - start)
        block = out / f"block{start // EVAL_BLOCK}"
        info = block / "eval_info.json"
        if not (info.exists() and json.loads(info.read_text())["overall"]["n_episodes"] == n):
            shutil.rmtree(block, ignore_errors=True)  # a stopped or smaller block is run again whole
            run(
                [
                    *eval_command(
                        ckpt,
                        args.task,
                        args.image_size,
                        args.episode_length,
                        n,
                        first_seed + start,
                        block,
                        env_type=getattr(args, "env_type", "patchwam_metaworld"),
                        outcomes_path=block / OUTCOMES,
                        cameras=getattr(args, "cameras", ""),
                    ),
                    *extra,
                ],
                block.with_suffix(".log"),
            )
        successes += json.loads(info.read_text())["overall"]["pc_success"] / 100 * n
    return successes / n_episodes


def folder_name(task: str) -> str:
    """A task's (or a set of tasks') name as one folder's: ``libero_object/3`` -> ``libero_object-3``."""
    return task.replace("/", "-")


def eval_dir(run_dir: Path, task: str, instruction: str, updates: int) -> Path:
    """Where a checkpoint's evaluation on one task under one instruction condition is kept."""
    condition = re.sub(r"[^\w-]+", "_", instruction)  # "halfway, partner's" -> "halfway_partner_s"
    return run_dir / f"eval_{folder_name(task)}_{condition}_{updates}"


def block_infos(eval_dir: Path, episodes: int) -> list[dict] | None:
    """The ``eval_info.json`` of each block of ``EVAL_BLOCK`` seeds that the first ``episodes``
    episodes of an evaluation span, or None where one is missing."""
    files = [eval_dir / f"block{k}" / "eval_info.json" for k in range(math.ceil(episodes / EVAL_BLOCK))]
    return [json.loads(f.read_text()) for f in files] if all(f.exists() for f in files) else None


def median_max_reward(eval_dir: Path, episodes: int) -> float | None:
    """The median over the first ``episodes`` episodes of each one's highest reward, from the
    ``eval_info.json`` of ``lerobot-eval`` in each block: how far a policy gets where it does not
    succeed (MetaWorld's shaped reward reaches 10 at success and, in its pick-and-place tasks, passes 1
    once the object is grasped)."""
    infos = block_infos(eval_dir, episodes)
    if infos is None:
        raise FileNotFoundError(f"{eval_dir} lacks a block of its first {episodes} episodes.")
    rewards = [r for info in infos for t in info.get("per_task", []) for r in t["metrics"]["max_rewards"]]
    return statistics.median(rewards[:episodes]) if rewards else None


def block_success(eval_dir: Path, episodes: int) -> float | None:
    """Success over the first ``episodes`` episodes of an evaluation (whole blocks), or None where a
    block is missing."""
    infos = block_infos(eval_dir, episodes)
    if infos is None:
        return None
    overall = [i["overall"] for i in infos]
    return sum(o["pc_success"] / 100 * o["n_episodes"] for o in overall) / sum(
        o["n_episodes"] for o in overall
    )


def evaluated(
    ckpt: Path, out: Path, env: Namespace, args, episodes: int, extra: tuple[str, ...] = ()
) -> dict:
    """Success over ``episodes`` episodes and the time it took (read back when done, also when more
    episodes were evaluated: an earlier run's settings are kept, not redone)."""
    summary = out / "summary.json"
    if summary.exists() and (s := json.loads(summary.read_text()))["episodes"] >= episodes:
        return s
    t = time.perf_counter()
    rate = evaluate(ckpt, out, env, episodes, extra, first_seed=args.eval_seed)
    s = {"success": rate, "episodes": episodes, "eval_s": time.perf_counter() - t}
    s |= grasp_rates(episode_results(out, episodes, args.eval_seed))
    summary.write_text(json.dumps(s))
    return s


def grasp_rates(episodes: list[dict]) -> dict:
    """How often the object was grasped and lifted over the episodes the env recorded outcomes of
    (``episode_results``): ``{"grasped", "lifted"}`` (``lifted`` None where no lift was measured), or
    ``{}`` where none was recorded."""
    recorded = [e for e in episodes if "grasped" in e]
    if not recorded:
        return {}
    lifts = [bool(e["lifted"]) for e in recorded if e["lifted"] is not None]
    return {
        "grasped": statistics.fmean(bool(e["grasped"]) for e in recorded),
        "lifted": statistics.fmean(lifts) if lifts else None,
    }


def zero_action(out: Path, task: str, episode_length: int, args) -> float | None:
    """The zero action's success on the comparison's evaluation seeds and episode length (the floor a
    success rate is read against), computed once and kept under ``out/zero_action``. None on LIBERO,
    not measured: there the zero action holds the arm still and no task starts done, and its
    episodes would run to the step limit (280 on LIBERO-Object: a quarter of an hour of simulation
    for 20 episodes of one task)."""
    if is_libero(task):
        return None
    done = out / "zero_action" / f"{task}_{args.eval_seed}_{args.eval_episodes}x{episode_length}.json"
    if not done.exists():
        rate = zero_action_success(task, args.image_size, args.eval_episodes, args.eval_seed, episode_length)
        done.parent.mkdir(parents=True, exist_ok=True)
        done.write_text(json.dumps({"success": rate}))
    return json.loads(done.read_text())["success"]


def episode_results(eval_dir: Path, episodes: int, first_seed: int) -> list[dict]:
    """Each of the first ``episodes`` episodes of an evaluation: its seed, success, highest and summed
    reward, from the blocks' ``eval_info.json`` (episode ``k`` ran on seed ``first_seed + k``), and
    where the env wrote them (``OUTCOMES``), whether it grasped the object and how far it lifted it
    (``grasped``, ``max_lift``, ``lifted``)."""
    infos = block_infos(eval_dir, episodes)
    if infos is None:
        raise FileNotFoundError(f"{eval_dir} lacks a block of its first {episodes} episodes.")
    metrics = [t["metrics"] for info in infos for t in info.get("per_task", [])]
    rows = [
        {"success": bool(s), "max_reward": float(m), "sum_reward": float(r)}
        for t in metrics
        for s, m, r in zip(t["successes"], t["max_rewards"], t["sum_rewards"], strict=True)
    ]
    outcomes = {}
    for k in range(math.ceil(episodes / EVAL_BLOCK)):
        outcomes |= read_outcomes(eval_dir / f"block{k}" / OUTCOMES)
    out = []
    for k, row in enumerate(rows[:episodes]):
        seed = first_seed + k
        grasp = {f: outcomes[seed][f] for f in ("grasped", "max_lift", "lifted")} if seed in outcomes else {}
        out.append({"seed": seed, **row, **grasp})
    return out

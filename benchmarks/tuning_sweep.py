"""The declared tuning sweep: the same number of settings for every model, tried on the same two
tasks at the comparison's budget, scored on tuning seeds that no reported table uses.

    OMP_NUM_THREADS=1 MUJOCO_GL=egl taskset -c 0 .venv/bin/python -m benchmarks.tuning_sweep \
        --output outputs/tuning_sweep --tasks button-press-topdown-v3
    OMP_NUM_THREADS=1 MUJOCO_GL=egl taskset -c 1 .venv/bin/python -m benchmarks.tuning_sweep \
        --output outputs/tuning_sweep --tasks peg-insert-side-v3
    .venv/bin/python -m benchmarks.tuning_sweep --output outputs/tuning_sweep --report-only
    .venv/bin/python -m benchmarks.tuning_sweep --report-only --from benchmarks/results/tuning_sweep.json

The protocol, fixed before any run (``POINTS``, ``TUNING_TASKS``, ``TUNING_SEED``):
- **Seven settings per model.** Six declared here: a base and five changes to it, one axis each
  (the axes the comparison's review asked for). The seventh is decided by a rule, the same for
  every model: the two changes that scored best, merged (``combined``; where two set the same
  field, the next best change is taken instead). It runs once the six have been scored on both
  tasks. One change, ACT's larger feature map, was declared as
  ``--policy.replace_final_stride_with_dilation=true``, which LeRobot's ACT cannot build with a
  ResNet-18 (torchvision's ``BasicBlock`` refuses dilation, pytorch/vision#4801); it runs as the
  issue's other way to the same end: the frames enlarged to 128x128 (each 64x64 pixel repeated,
  ``UPSAMPLE``), where the ResNet ends at 4x4, with no more detail than the others see.
- **A setting that measures a CPU feature runs where the CPU has it.** PatchWAM's ``bf16`` is
  the review's "bf16 autocast (on a CPU with AMX)" (``NEEDS_AMX``): without AMX, bf16 products run
  10-25x slower than fp32, so the point would train a few dozen updates in the budget and evaluate
  for hours. On a CPU without AMX it is not run, and PatchWAM's combined setting merges the best two
  of its other four changes: one try fewer for PatchWAM, none fewer for a peer.
- **The same training for all**: 50 scripted demonstrations a task (action noise 0.1, 64x64
  ``corner2`` frames), one ``lerobot-train`` per setting for ``--budget-minutes`` of wall clock on
  one core (``harness/training.py``), training seed 0. Every model runs its LeRobot optimizer
  preset's type and fields (``OPTIMIZER``), with the learning rate a sweep axis, and one
  schedule: a linear warm-up over 50 updates, then a cosine to zero over the budget's wall clock
  (``--scheduler.type=wall_clock_cosine``: a schedule over updates cannot decay within a time
  budget whose number of updates is unknown).
- **Scored alike**: 20 episodes a task on seeds ``TUNING_SEED``-``TUNING_SEED + 19`` (used by no
  reported table), for the task's longest demonstration plus 50% steps. A setting's score is its
  success averaged over the two tasks, ties broken by the average of each task's median max
  reward. The best of a model's seven is its setting in the comparison's table.
- **Rerun rule**: a run is redone only if it crashed, shared its core with another heavy process,
  or ran while the other core did anything but another of the sweep's runs (two sweep processes,
  one per core, nothing beside them); each redo is listed in ``redo.json`` with its reason. A
  training stopped before its budget (an interrupted sweep) starts again from scratch.
- **One kind of machine, one speed**: every run records the CPU it ran on and the host's measured
  fp32 speed (``harness/machine.py``), and a folder whose runs were made on another kind, or on a
  host more than 1.5x faster or slower, refuses new ones: minutes are not comparable between CPUs
  (bf16 is several times faster than fp32 on one with AMX, tens of times slower on one without),
  nor between leases of one CPU model (two "AMD EPYC" leases trained at rates 1.8-2.2x apart). A
  run made on a host of another speed than the folder's is redone (``--redo``, the reason listed).

Each run's per-episode results (seed, success, max and summed reward) are written beside it and
gathered, with every run's flags, updates and training and evaluation time, into
``sweep.json``; ``--report-only --from FILE`` rebuilds ``sweep.md`` from such a file alone (the
published one is ``benchmarks/results/tuning_sweep.json``). Resumable in the same way as the
comparison: data, codecs, finished trainings and evaluated blocks are reused, and processes given
disjoint ``--tasks`` or ``--models`` share one ``--output``. On a fresh clone, ``--restore
benchmarks/results/tuning_sweep.json`` first writes the published runs as finished (on a machine of
their kind: the folder then refuses another), so the sweep goes on where it was published.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
from argparse import Namespace
from pathlib import Path

from lerobot_patchwam.commands.fit_codec import fit_codec
from lerobot_patchwam.commands.runner import own_process_tmp
from lerobot_patchwam.sim.record import evaluation_episode_length, longest_demonstrations

from .harness.evaluation import episode_results, evaluated
from .harness.machine import machine, recorded_speeds, same_machine
from .harness.peers import (
    EARLIER_DEMO,
    MODELS,
    POLICY_TYPES,
    UPSAMPLE,
    description,
    recording,
    upsample_of,
)
from .harness.rerun import redo, redo_line, redone, restore_log
from .harness.training import train

TUNING_TASKS = ("button-press-topdown-v3", "peg-insert-side-v3")  # one easy, one medium
TUNING_SEED = 3000  # the tuning episodes' first seed; tables use 1000+ (the first) and 7000+ (its rerun)
TUNING_EPISODES = 20
TRAINING_SEED = 0
WARMUP_UPDATES = 50

# Each model's LeRobot optimizer preset (type and fields); the learning rate is swept.
OPTIMIZER = {
    "PatchWAM": {
        "type": "adamw",
        "lr": "3e-4",
        "betas": "[0.9,0.999]",
        "weight_decay": "1e-2",
        "grad_clip_norm": "1.0",
    },
    "ACT": {"type": "adamw", "lr": "1e-4", "weight_decay": "1e-4", "grad_clip_norm": "10.0"},
    "Diffusion Policy": {
        "type": "adam",
        "lr": "1e-4",
        "betas": "[0.95,0.999]",
        "eps": "1e-8",
        "weight_decay": "1e-6",
        "grad_clip_norm": "10.0",
    },
}

# The declared settings: a base (on top of ``harness/peers.py``: ``PATCHWAM_CONFIG`` and ``PEERS``)
# and five single changes to it. Keys are ``lerobot-train`` flags without the leading dashes, but
# ``UPSAMPLE`` (``harness/peers.py``): the frames recorded and evaluated at that multiple of the size.
POINTS: dict[str, dict[str, dict[str, str]]] = {
    "PatchWAM": {
        # the demo's configuration when the sweep was declared: noisy prefix, K = 5, replanning every
        # 2 actions, fp32, batch 8 (the demo's configuration has since become the sweep's choice)
        "base": dict(EARLIER_DEMO),
        "clean, K=2": {"policy.prefix_conditioning": "clean", "policy.num_inference_steps": "2"},
        "bf16": {"policy.dtype": "bfloat16"},
        "batch 32": {"batch_size": "32"},
        "lr 1e-3": {"optimizer.lr": "1e-3"},
        "replan every 4": {"policy.n_action_steps": "4"},
    },
    "ACT": {
        # lr 1e-4 everywhere (backbone included), 10 of the 20 actions executed, batch 8
        "base": {"policy.n_action_steps": "10"},
        "lr 3e-4": {"optimizer.lr": "3e-4"},
        "1 action, ensembled": {"policy.n_action_steps": "1", "policy.temporal_ensemble_coeff": "0.01"},
        "5 actions": {"policy.n_action_steps": "5"},
        "4x4 feature map": {UPSAMPLE: "2"},  # 128x128 frames from 64x64 renders (the docstring)
        "batch 32": {"batch_size": "32"},
    },
    "Diffusion Policy": {
        # a CPU-sized U-Net, GroupNorm, random 56x56 crops, batch 32, DDIM 10 steps
        "base": {
            "policy.down_dims": "[64,128,256]",
            "policy.use_group_norm": "true",
            "policy.crop_shape": "[56,56]",
            "batch_size": "32",
        },
        "U-Net 128-256-512": {"policy.down_dims": "[128,256,512]"},
        "DDIM 20 steps": {"policy.num_inference_steps": "20"},
        "batch 8": {"batch_size": "8"},
        "lr 3e-4": {"optimizer.lr": "3e-4"},
        "no crop": {"policy.crop_shape": "null"},
    },
}


# Settings run only on a CPU with AMX (the protocol's fourth rule).
NEEDS_AMX = {"PatchWAM": ("bf16",)}


def point_flags(model: str, point: str, budget_minutes: float, points: dict) -> dict[str, str]:
    """The ``lerobot-train`` flags a setting adds to the comparison's command of ``model``."""
    flags = {"use_policy_training_preset": "false"}
    flags |= {f"optimizer.{k}": v for k, v in OPTIMIZER[model].items()}
    flags |= {
        "scheduler.type": "wall_clock_cosine",
        "scheduler.num_warmup_steps": str(WARMUP_UPDATES),
        "scheduler.budget_s": str(60 * budget_minutes),
    }
    return flags | points["base"] | points[point]


def combined(scores: dict[str, tuple[float, float]], points: dict) -> dict[str, str] | None:
    """The seventh setting: the two best-scoring changes merged (the next best where two set the
    same flag), or None until every change has a score."""
    changes = [p for p in points if p not in ("base", "combined")]
    if any(p not in scores for p in changes):
        return None
    ranked = sorted(changes, key=lambda p: scores[p], reverse=True)
    first = ranked[0]
    second = next((p for p in ranked[1:] if not set(points[p]) & set(points[first])), None)
    if second is None:
        return None
    return {"from": [first, second], **points[first], **points[second]}


def task_data(out: Path, task: str, args, upsample: int = 1) -> Path:
    """The task's demonstrations, ``data/TASK`` (``data/TASK_xN`` enlarged: ``recording``)."""
    return recording(out / "data" / task, task, args.episodes, args.image_size, upsample, action_noise=0.1)


def run_dir_of(out: Path, task: str, model: str, point: str) -> Path:
    return out / "runs" / task / model.replace(" ", "_") / point.replace(" ", "_").replace(",", "")


def run_point(model, point, flags, task, data, codec, out, args) -> dict:
    """Train one setting on one task, evaluate it on the tuning seeds -> the run's record."""
    run_dir = run_dir_of(out, task, model, point)
    done = run_dir / "run.json"
    if done.exists():
        return json.loads(done.read_text())
    upsample = upsample_of(model, flags)
    if upsample != 1:  # the same episodes, recorded enlarged
        data = task_data(out, task, args, upsample)
    image_size = args.image_size * upsample
    load_before = os.getloadavg()
    train_args = Namespace(
        image_size=image_size,
        batch_size=8,
        budget_minutes=args.budget_minutes,
        eval_every_minutes=None,
        flags={t: {} for t in POLICY_TYPES.values()} | {POLICY_TYPES[model]: flags},
    )
    training = train(model, data, codec, run_dir, TRAINING_SEED, train_args)
    load_after = os.getloadavg()
    env = Namespace(
        task=task,
        env_type="patchwam_metaworld",
        image_size=image_size,
        episode_length=evaluation_episode_length(longest_demonstrations(data)[description(task)]),
    )
    final = training["checkpoints"][-1]
    where = run_dir / f"eval_{task}_tuning_{final['step']}"
    res = evaluated(
        Path(final["path"]) / "pretrained_model",
        where,
        env,
        Namespace(eval_seed=TUNING_SEED),
        args.episodes_eval,
        extra=(f"--env.upsample={upsample}",) if upsample != 1 else (),
    )
    record_ = {
        "task": task,
        "model": model,
        "point": point,
        "flags": flags,
        "updates": training["updates"],
        "train_s": final["elapsed_s"],
        "eval_s": res["eval_s"],
        "episode_length": env.episode_length,
        "load_1min": [load_before[0], load_after[0]],
        "machine": training["machine"],  # what the training ran on (harness/training.py)
        "episodes": episode_results(where, args.episodes_eval, TUNING_SEED),
    }
    done.write_text(json.dumps(record_, indent=2))
    return record_


def score(runs: list[dict]) -> tuple[float, float]:
    """(success averaged over tasks, average of each task's median max reward)."""
    success = statistics.fmean(statistics.fmean(e["success"] for e in r["episodes"]) for r in runs)
    reward = statistics.fmean(statistics.median(e["max_reward"] for e in r["episodes"]) for r in runs)
    return success, reward


def scores_of(runs: list[dict], model: str, tasks) -> dict[str, tuple[float, float]]:
    """Each setting of ``model`` scored over ``tasks``, where it has a run on every one."""
    mine = [r for r in runs if r["model"] == model]
    out = {}
    for point in dict.fromkeys(r["point"] for r in mine):
        per_task = [r for r in mine if r["point"] == point]
        if {r["task"] for r in per_task} >= set(tasks):
            out[point] = score([r for r in per_task if r["task"] in tasks])
    return out


def report(sweep: dict, tasks=TUNING_TASKS) -> str:
    """The sweep's table (markdown) from a ``sweep.json``: one row per setting, its successes per
    task, score, updates and evaluation minutes; then the machines and the redone runs."""
    runs = sweep["runs"]
    lines = [
        f"| model | setting | {' | '.join(tasks)} | score (success, median max reward) | updates | eval (min) |",
        "|---|---|" + "---|" * len(tasks) + "---|---|---|",
    ]
    best = {m: c["setting"] for m, c in chosen(runs, tasks).items()}
    for model in MODELS:
        scores = scores_of(runs, model, tasks)
        for point in dict.fromkeys(r["point"] for r in runs if r["model"] == model):
            mine = {r["task"]: r for r in runs if r["model"] == model and r["point"] == point}
            cells = [
                f"{sum(e['success'] for e in mine[t]['episodes'])}/{len(mine[t]['episodes'])}"
                if t in mine
                else "-"
                for t in tasks
            ]
            s = f"{100 * scores[point][0]:.0f}%, {scores[point][1]:.2f}" if point in scores else "-"
            updates = " / ".join(str(mine[t]["updates"]) if t in mine else "-" for t in tasks)
            evals = " / ".join(f"{mine[t]['eval_s'] / 60:.1f}" if t in mine else "-" for t in tasks)
            name = f"**{point}**" if best.get(model) == point else point
            lines.append(f"| {model} | {name} | {' | '.join(cells)} | {s} | {updates} | {evals} |")
    names = ", ".join(f"{m}: {p}" for m, p in best.items())
    lines += ["", f"Best so far (bold): {names or 'none'}."]
    if runs and not any(r.get("machine", {}).get("amx") for r in runs):
        skipped = ", ".join(f"{m} {p}" for m in MODELS for p in not_run_here(m, amx=False))
        lines += [f"Not run on a CPU without AMX: {skipped}."]
    machines = sorted(
        {
            f"{r['machine']['cpu']} ({r['machine']['capability']}, AMX {'yes' if r['machine']['amx'] else 'no'})"
            for r in runs
            if "machine" in r
        }
    )
    lines += [f"Machine: {'; '.join(machines)}."] if machines else []
    speeds = recorded_speeds(runs)
    if speeds:
        lines += [
            f"Host speed (fp32 GFLOP/s, one thread): {min(speeds):.0f}-{max(speeds):.0f} over {len(speeds)} "
            f"runs; not recorded for {len(runs) - len(speeds)}."
        ]
    steals = [
        r["machine"]["steal_share"] for r in runs if r.get("machine", {}).get("steal_share") is not None
    ]
    if steals:
        lines += [
            f"Hypervisor steal during training (the core's time given to another guest): "
            f"{100 * min(steals):.1f}-{100 * max(steals):.1f}% over {len(steals)} runs."
        ]
    lines += [redo_line(sweep.get("redo", [])), ""]
    return "\n".join(lines)


def chosen(runs: list[dict], tasks=TUNING_TASKS) -> dict[str, dict]:
    """Each model's best-scoring setting so far (its name, score and flags): what the comparison's
    ``--settings`` trains."""
    out = {}
    for model in MODELS:
        scores = scores_of(runs, model, tasks)
        if scores:
            best = max(scores, key=scores.get)
            flags = next(r["flags"] for r in runs if r["model"] == model and r["point"] == best)
            out[model] = {"setting": best, "score": list(scores[best]), "flags": flags}
    return out


def restore(out: Path, sweep_json: Path) -> int:
    """Writes the runs of a published ``sweep.json`` under ``out`` as finished where ``out`` lacks
    them, so that a fresh clone continues a sweep without redoing it; returns how many."""
    restored, published = 0, json.loads(sweep_json.read_text())
    restore_log(out, published.get("redo", []))
    for r in published["runs"]:
        done = run_dir_of(out, r["task"], r["model"], r["point"]) / "run.json"
        if not done.exists():
            done.parent.mkdir(parents=True, exist_ok=True)
            done.write_text(json.dumps(r, indent=2))
            restored += 1
    return restored


def gather(out: Path) -> list[dict]:
    return [json.loads(f.read_text()) for f in sorted((out / "runs").glob("*/*/*/run.json"))]


def not_run_here(model: str, amx: bool) -> tuple[str, ...]:
    """The declared settings of ``model`` that a CPU without AMX does not run (``NEEDS_AMX``)."""
    return () if amx else NEEDS_AMX.get(model, ())


def settings(model: str, out: Path, amx: bool) -> list[tuple[str, dict[str, str]]]:
    """The settings of ``model`` that can run now on a CPU with or without AMX: the six declared
    (less ``not_run_here``), and the combined one once those are scored on every tuning task."""
    points = {p: f for p, f in POINTS[model].items() if p not in not_run_here(model, amx)}
    merged = combined(scores_of(gather(out), model, TUNING_TASKS), points)
    if merged is not None:
        points["combined"] = {k: v for k, v in merged.items() if k != "from"}
    return list(points.items())


def sweep(out: Path, args) -> None:
    """Record and fit each task's data once, then run every setting not yet run: the six declared
    ones setting by setting with the models interleaved, then the combined ones. Refused where the
    folder's runs were made on another kind of machine."""
    here = machine()
    same_machine(gather(out), here, str(out))
    for task in args.tasks:
        codec = out / "codec" / task
        if not codec.exists():
            fit_codec(task_data(out, task, args), codec, patch_size=8, token_dim=48)
    declared = max(len(p) for p in POINTS.values())
    for phase in (range(declared), ["combined"]):  # the combined settings once the declared have run
        for task in args.tasks:
            data, codec = out / "data" / task, out / "codec" / task
            for i in phase:
                for model in args.models:  # setting by setting, the models interleaved
                    points = dict(settings(model, out, here["amx"]))
                    names = [p for p in points if p != "combined"]
                    if i == "combined":
                        name = i
                    else:
                        name = names[i] if i < len(names) else None
                    if name not in points or (args.points and name not in args.points):
                        continue
                    flags = point_flags(model, name, args.budget_minutes, points)
                    r = run_point(model, name, flags, task, data, codec, out, args)
                    wins = sum(e["success"] for e in r["episodes"])
                    print(f"{model} / {name} / {task}: {wins}/{len(r['episodes'])}", flush=True)
    for model in args.models:
        if "combined" not in dict(settings(model, out, here["amx"])):
            print(f"{model}: the combined setting waits for every change's score on both tasks", flush=True)


@own_process_tmp()
def main(argv: list[str] | None = None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--output", type=Path, default=Path("outputs/tuning_sweep"))
    p.add_argument("--tasks", nargs="+", default=list(TUNING_TASKS), choices=TUNING_TASKS)
    p.add_argument("--models", nargs="+", default=list(MODELS), choices=MODELS)
    p.add_argument("--points", nargs="+", default=None, help="only these settings (default: all seven)")
    p.add_argument("--budget-minutes", type=float, default=17.0)
    p.add_argument("--image-size", type=int, default=64)
    p.add_argument("--episodes", type=int, default=50, help="expert demonstrations per task")
    p.add_argument("--episodes-eval", type=int, default=TUNING_EPISODES)
    p.add_argument("--report-only", action="store_true", help="write the table of the finished runs")
    p.add_argument("--redo", nargs="+", default=[], help="TASK/MODEL/SETTING runs to redo (the rerun rule)")
    p.add_argument(
        "--restore", type=Path, default=None, help="a published sweep.json whose runs count as finished here"
    )
    p.add_argument("--reason", default="", help="why --redo: crashed, or shared its core")
    p.add_argument("--from", dest="source", type=Path, default=None, help="a sweep.json to report from")
    args = p.parse_args(argv)
    out = args.output.resolve()
    out.mkdir(parents=True, exist_ok=True)
    record_args = {
        k: v
        for k, v in vars(args).items()
        if k in ("budget_minutes", "image_size", "episodes", "episodes_eval")
    }
    if args.restore:
        print(f"Restored {restore(out, args.restore)} finished runs from {args.restore}", flush=True)
    for run in args.redo:
        redo(
            out, run, "run.json", args.reason, lambda r: {"updates": r["updates"], "episodes": r["episodes"]}
        )
    if args.source:
        sweep_ = json.loads(args.source.read_text())
    else:
        if not args.report_only:
            sweep(out, args)
        runs = gather(out)
        sweep_ = {"args": record_args, "chosen": chosen(runs), "runs": runs, "redo": redone(out)}
        (out / "sweep.json").write_text(json.dumps(sweep_, indent=2))
    table = report(sweep_)
    (out / "sweep.md").write_text(table)
    print(table)


if __name__ == "__main__":
    main()

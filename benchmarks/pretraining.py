"""The pretraining experiment, declared before its runs: does PatchWAM pretrained on MetaWorld's MT10,
and on action-free video besides, fine-tune better on tasks it has never seen than ACT pretrained
on MT10?

    export OMP_NUM_THREADS=1 MUJOCO_GL=egl
    taskset -c 0 .venv/bin/python -m benchmarks.pretraining --output outputs/pretraining --only 'data/*'
    S="--settings benchmarks/results/tuning_sweep.json"  # the sweep's choice, declared in RESULTS.md
    taskset -c 0 .venv/bin/python -m benchmarks.pretraining --output outputs/pretraining $S --only 'pretrain/PatchWAM/mt10'
    taskset -c 1 .venv/bin/python -m benchmarks.pretraining --output outputs/pretraining $S --only 'pretrain/ACT/mt10'
    taskset -c 0 .venv/bin/python -m benchmarks.pretraining --output outputs/pretraining $S --only 'finetune/basketball-v3/*'
    .venv/bin/python -m benchmarks.pretraining --output outputs/pretraining --list     # what has run
    .venv/bin/python -m benchmarks.pretraining --output outputs/pretraining --report-only

The protocol, fixed before any run (the constants below):
- **Pretraining data.** MT10 (``MT10_TASKS``, MetaWorld's own list): 50 scripted demonstrations a
  task, as every recording here (action noise 0.1, 64x64 ``corner2`` frames). Action-free video of
  ten further tasks (``VIDEO_TASKS``, none in MT10 or among the new tasks): per task 20 expert
  episodes executed with action noise 0.3 and 10 perturbed ones with action noise 1.0, kept
  whatever their outcome, recorded with ``--action-free`` (actions stored as placeholders marked
  missing) and mixed with MT10 by ``patchwam-mix``.
- **Pretraining**, ``PRETRAIN_MINUTES`` of wall clock on one core for each model: PatchWAM on MT10,
  PatchWAM on MT10 + video, ACT on MT10 (ACT has no use for frames without actions). PatchWAM's PCA
  codec is fitted on its pretraining data's frames.
- **New tasks** (``NEW_TASKS``): basketball-v3 and assembly-v3 (a medium and a hard task of the
  comparison, outside MT10) and sweep-into-v3 (medium) and handle-press-side-v3 (easy), outside
  MT10 and the video. 50 demonstrations each (recorded as above).
- **Fine-tuning**, five variants per task: PatchWAM and ACT from scratch, PatchWAM and ACT
  fine-tuned from their MT10 pretraining (``lerobot-train --policy.path=PRETRAINED``), PatchWAM
  fine-tuned from MT10 + video; ``FINETUNE_MINUTES`` on one core, training seeds 0, 1, 2. A model
  from scratch uses a codec fitted on the task's demonstrations; a fine-tuned one keeps its
  checkpoint's. Every training (pretraining included) runs the comparison's settings
  (``harness/peers.py``) with each model's LeRobot optimizer preset and the wall-clock cosine
  schedule (``tuning_sweep.point_flags(model, "base")``), or the tuning sweep's choice with
  ``--settings OUTPUT/sweep.json``.
- **Demonstrations**: PatchWAM fine-tuned from MT10 + video also on the first 10 and 25 of each
  new task's demonstrations, seeds 0, 1, 2.
- **Scored** on ``EVAL_EPISODES`` episodes a run on seeds ``EVAL_SEED`` onwards (used by no other
  experiment), for the task's longest demonstration plus 50% steps; the differences pooled over
  the new tasks with the two-level bootstrap of ``harness/stats.py``. The world model: future-frame
  PSNR/SSIM against copying the current frame on 10 held-out episodes a task (recording seeds
  ``HELDOUT_SEED`` onwards), for every PatchWAM run.
- **Rerun rule** (the tuning sweep's): a run is redone only if it crashed, shared its core with
  another heavy process, or ran while the other core did anything but another run of this
  experiment; a training stopped before its budget starts again from scratch.

Every run has an id (``data/mt10``, ``pretrain/PatchWAM/mt10-video``,
``finetune/basketball-v3/PatchWAM_mt10/seed0``, ...); ``--only PATTERN`` (shell patterns) runs
those that match, in the declared order, skipping finished ones, so that the experiment runs in
pieces, one process per core on disjoint patterns. A run whose inputs are missing names the run
that makes them. ``results.json`` gathers every finished run; ``--report-only`` writes
``report.md`` from it.
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import statistics
from argparse import Namespace
from dataclasses import dataclass, field
from pathlib import Path

from lerobot_patchwam.commands.fit_codec import fit_codec
from lerobot_patchwam.commands.mix import mix
from lerobot_patchwam.commands.runner import own_process_tmp
from lerobot_patchwam.sim.record import evaluation_episode_length, longest_demonstrations, record
from lerobot_patchwam.sim.tasks import MT10_TASKS

from .harness.evaluation import episode_results, evaluated
from .harness.machine import machine, same_machine
from .harness.peers import POLICY_TYPES, description, tuned_flags
from .harness.stats import bootstrap_difference, verdict
from .harness.training import train
from .tuning_sweep import POINTS, point_flags

VIDEO_TASKS = (
    "button-press-v3",
    "dial-turn-v3",
    "door-close-v3",
    "faucet-open-v3",
    "lever-pull-v3",
    "plate-slide-v3",
    "coffee-push-v3",
    "bin-picking-v3",
    "hammer-v3",
    "pick-out-of-hole-v3",
)
NEW_TASKS = ("basketball-v3", "assembly-v3", "sweep-into-v3", "handle-press-side-v3")
PRETRAIN_MINUTES = 120.0
FINETUNE_MINUTES = 17.0
SEEDS = (0, 1, 2)
DEMOS = 50
FEWER_DEMOS = (10, 25)
EVAL_SEED = 8000
EVAL_EPISODES = 20
HELDOUT_SEED = 5000
HELDOUT_EPISODES = 10
IMAGE_SIZE = 64
# (model, pretraining): the fine-tuning variants; pretraining None is from scratch
VARIANTS = (
    ("PatchWAM", None),
    ("PatchWAM", "mt10"),
    ("PatchWAM", "mt10-video"),
    ("ACT", None),
    ("ACT", "mt10"),
)
PRETRAININGS = (("PatchWAM", "mt10"), ("PatchWAM", "mt10-video"), ("ACT", "mt10"))


@dataclass(frozen=True)
class Run:
    id: str
    kind: str
    params: dict = field(default_factory=dict, hash=False, compare=False)


def variant_name(model: str, pretraining: str | None, demos: int = DEMOS) -> str:
    name = f"{model}_{pretraining or 'scratch'}"
    return name if demos == DEMOS else f"{name}_{demos}demos"


def declared_runs() -> list[Run]:
    """Every run of the experiment, in the order they can run."""
    runs = [
        Run("data/mt10", "record", {"task": ",".join(MT10_TASKS), "episodes": DEMOS, "noise": 0.1}),
        Run(
            "data/video-expert",
            "record",
            {"task": ",".join(VIDEO_TASKS), "episodes": 20, "noise": 0.3, "action_free": True},
        ),
        Run(
            "data/video-perturbed",
            "record",
            {"task": ",".join(VIDEO_TASKS), "episodes": 10, "noise": 1.0, "action_free": True, "seed": 100},
        ),
        Run("data/mt10-video", "mix", {"sources": ["mt10", "video-expert", "video-perturbed"]}),
        Run("codec/mt10", "codec", {"data": "mt10"}),
        Run("codec/mt10-video", "codec", {"data": "mt10-video"}),
    ]
    for task in NEW_TASKS:
        runs += [Run(f"data/{task}", "record", {"task": task, "episodes": DEMOS, "noise": 0.1})]
        runs += [
            Run(f"data/{task}-{n}", "record", {"task": task, "episodes": n, "noise": 0.1})
            for n in FEWER_DEMOS
        ]
        runs += [
            Run(
                f"data/{task}-heldout",
                "record",
                {"task": task, "episodes": HELDOUT_EPISODES, "noise": 0.1, "seed": HELDOUT_SEED},
            ),
            Run(f"codec/{task}", "codec", {"data": task}),
        ]
    runs += [Run(f"pretrain/{m}/{p}", "pretrain", {"model": m, "data": p}) for m, p in PRETRAININGS]
    # the declared contrasts first (every variant, seed by seed), then the demonstration counts
    variants = [(m, p, DEMOS) for m, p in VARIANTS] + [("PatchWAM", "mt10-video", n) for n in FEWER_DEMOS]
    for fewer in (False, True):
        for seed in SEEDS:
            for task in NEW_TASKS:
                for model, pretraining, demos in variants:
                    if (demos != DEMOS) != fewer:
                        continue
                    name = variant_name(model, pretraining, demos)
                    params = {"task": task, "model": model, "pretraining": pretraining, "seed": seed}
                    runs.append(
                        Run(f"finetune/{task}/{name}/seed{seed}", "finetune", params | {"demos": demos})
                    )
    return runs


def selected(runs: list[Run], patterns: list[str] | None) -> list[Run]:
    return [r for r in runs if not patterns or any(fnmatch.fnmatchcase(r.id, p) for p in patterns)]


def done_file(out: Path, run: Run) -> Path:
    """Where a finished run's record is kept (beside its outputs, not inside a dataset's folder)."""
    return out / "done" / f"{run.id}.json"


def machine_of(record_: dict) -> dict | None:
    return record_.get("machine") or record_.get("training", {}).get("machine")


def needed(path: Path, run_id: str) -> Path:
    """``path`` if it exists; else the run that makes it is named."""
    if not path.exists():
        raise SystemExit(f"{path} is missing: run `--only '{run_id}'` first.")
    return path


def training_args(model: str, budget_minutes: float, settings: Path | None) -> Namespace:
    """What ``harness.training.train`` takes: batch 8 at 64x64 for ``budget_minutes``, in the base
    setting of ``model`` (or the sweep's choice) on the wall-clock cosine schedule of that budget."""
    if settings is not None:
        flags = tuned_flags(settings, budget_minutes)[POLICY_TYPES[model]]
    else:
        flags = point_flags(model, "base", budget_minutes, POINTS[model])
    return Namespace(
        image_size=IMAGE_SIZE,
        batch_size=8,
        budget_minutes=budget_minutes,
        eval_every_minutes=None,
        flags={t: {} for t in POLICY_TYPES.values()} | {POLICY_TYPES[model]: flags},
    )


def execute(run: Run, out: Path, args) -> dict:
    """Do one run (data, codec, pretraining or fine-tuning with its evaluation) -> its record."""
    p = run.params
    if run.kind in ("record", "mix", "codec") and (out / run.id).exists():
        return {}  # written whole or not at all: it was made before its record was
    if run.kind == "record":
        summary = record(
            p["task"],
            out / run.id,
            p["episodes"],
            IMAGE_SIZE,
            seed=p.get("seed", 0),
            action_noise=p["noise"],
            successful_only=not p.get("action_free", False),
            action_free=p.get("action_free", False),
        )
        return {"summary": summary}
    if run.kind == "mix":
        sources = [needed(out / "data" / s, f"data/{s}") for s in p["sources"]]
        return {"summary": mix(sources, out / run.id)}
    if run.kind == "codec":
        fit_codec(
            needed(out / "data" / p["data"], f"data/{p['data']}"), out / run.id, patch_size=8, token_dim=48
        )
        return {}
    if run.kind == "pretrain":
        model, data = p["model"], p["data"]
        training = train(
            model,
            needed(out / "data" / data, f"data/{data}"),
            needed(out / "codec" / data, f"codec/{data}") if model == "PatchWAM" else None,
            out / run.id,
            0,
            training_args(model, args.pretrain_minutes, args.settings),
        )
        return {"training": training}
    return finetune(run, out, args)


def finetune(run: Run, out: Path, args) -> dict:
    p = run.params
    task, model, pretraining, demos = p["task"], p["model"], p["pretraining"], p["demos"]
    data_id = f"data/{task}" if demos == DEMOS else f"data/{task}-{demos}"
    data = needed(out / data_id, data_id)
    pretrained = None
    if pretraining is not None:
        pre = f"pretrain/{model}/{pretraining}"
        record_ = json.loads(needed(done_file(out, Run(pre, "pretrain")), pre).read_text())
        pretrained = Path(record_["training"]["checkpoints"][-1]["path"]) / "pretrained_model"
    from_scratch = model == "PatchWAM" and pretraining is None  # a fine-tuned one keeps its codec
    codec = needed(out / "codec" / task, f"codec/{task}") if from_scratch else None
    run_dir = out / run.id
    training = train(
        model,
        data,
        codec,
        run_dir,
        p["seed"],
        training_args(model, args.finetune_minutes, args.settings),
        pretrained=pretrained,
    )
    final = Path(training["checkpoints"][-1]["path"]) / "pretrained_model"
    longest = longest_demonstrations(needed(out / "data" / task, f"data/{task}"))[description(task)]
    env = Namespace(
        task=task,
        env_type="patchwam_metaworld",
        image_size=IMAGE_SIZE,
        episode_length=evaluation_episode_length(longest),
    )
    where = run_dir / f"eval_{task}_{EVAL_SEED}"
    res = evaluated(final, where, env, Namespace(eval_seed=EVAL_SEED), args.eval_episodes)
    record_ = {
        "task": task,
        "model": model,
        "pretraining": pretraining,
        "seed": p["seed"],
        "demos": demos,
        "updates": training["updates"],
        "eval_s": res["eval_s"],
        "machine": training["machine"],
        "episodes": episode_results(where, args.eval_episodes, EVAL_SEED),
    }
    if model == "PatchWAM":
        from lerobot_patchwam.world_model.scoring import future_frame_metrics

        heldout = needed(out / "data" / f"{task}-heldout", f"data/{task}-heldout")
        record_["world_model"] = future_frame_metrics(final, heldout, preview_path=run_dir / "preview.png")
    return record_


def gather(out: Path) -> dict[str, dict]:
    return {
        r.id: json.loads(done_file(out, r).read_text()) for r in declared_runs() if done_file(out, r).exists()
    }


def success_runs(results: dict[str, dict], name: str) -> dict[str, list[list[float]]]:
    """Per new task, one list of per-episode successes per finished run of the variant ``name``."""
    out: dict[str, list[list[float]]] = {}
    for run_id, r in results.items():
        if run_id.startswith("finetune/") and run_id.split("/")[2] == name:
            out.setdefault(r["task"], []).append([float(e["success"]) for e in r["episodes"]])
    return out


# The declared contrasts: (what, a, b), each a minus b.
CONTRASTS = (
    ("pretrained PatchWAM against pretrained ACT", "PatchWAM_mt10", "ACT_mt10"),
    ("PatchWAM with video against without", "PatchWAM_mt10-video", "PatchWAM_mt10"),
    ("PatchWAM pretrained against from scratch", "PatchWAM_mt10", "PatchWAM_scratch"),
    ("ACT pretrained against from scratch", "ACT_mt10", "ACT_scratch"),
    ("PatchWAM with video against ACT pretrained", "PatchWAM_mt10-video", "ACT_mt10"),
)


def report(results: dict[str, dict]) -> str:
    """The experiment's tables (markdown) from its gathered runs."""
    names = [variant_name(m, p) for m, p in VARIANTS]
    names += [variant_name("PatchWAM", "mt10-video", n) for n in FEWER_DEMOS]
    lines = ["| variant | " + " | ".join(NEW_TASKS) + " |", "|---|" + "---|" * len(NEW_TASKS)]
    for name in names:
        runs = success_runs(results, name)
        cells = []
        for task in NEW_TASKS:
            per_run = runs.get(task, [])
            cells.append(
                f"{100 * statistics.fmean(statistics.fmean(r) for r in per_run):.0f}% ({len(per_run)} runs)"
                if per_run
                else "-"
            )
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "| difference (pooled over the new tasks) | points | 95% interval | verdict |",
        "|---|---|---|---|",
    ]
    for what, a, b in CONTRASTS:
        ra, rb = success_runs(results, a), success_runs(results, b)
        try:
            d = bootstrap_difference(ra, rb)
        except ValueError:
            lines.append(f"| {what} | - | - | not run |")
            continue
        lo, hi = d["ci95"]
        lines.append(
            f"| {what} | {100 * d['difference']:+.0f} | {100 * lo:+.0f} to {100 * hi:+.0f} | {verdict(d)} "
            f"({len(d['tasks'])} tasks, {d['runs'][0]}/{d['runs'][1]} runs) |"
        )
    wm = [(i, r) for i, r in results.items() if "world_model" in r]
    if wm:
        lines += [
            "",
            "| run | PSNR (sampled) | PSNR (copy) | SSIM (sampled) | SSIM (copy) |",
            "|---|---|---|---|---|",
        ]
        for run_id, r in wm:
            w = r["world_model"]
            lines.append(
                f"| {run_id.removeprefix('finetune/')} | {w['sampled_psnr']:.2f} | {w['copy_psnr']:.2f} "
                f"| {w['sampled_ssim']:.3f} | {w['copy_ssim']:.3f} |"
            )
    return "\n".join(lines) + "\n"


@own_process_tmp()
def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--output", type=Path, default=Path("outputs/pretraining"))
    p.add_argument("--only", nargs="+", default=None, help="shell patterns of run ids (default: every run)")
    p.add_argument("--list", action="store_true", help="print every run id and whether it has run")
    p.add_argument("--report-only", action="store_true", help="write report.md from the finished runs")
    p.add_argument("--settings", type=Path, default=None, help="a tuning sweep's sweep.json to train with")
    p.add_argument("--pretrain-minutes", type=float, default=PRETRAIN_MINUTES)
    p.add_argument("--finetune-minutes", type=float, default=FINETUNE_MINUTES)
    p.add_argument("--eval-episodes", type=int, default=EVAL_EPISODES)
    args = p.parse_args(argv)
    out = args.output
    runs = selected(declared_runs(), args.only)
    if args.list:
        for r in runs:
            print(f"{'done' if done_file(out, r).exists() else '    '}  {r.id}")
        return
    if not args.report_only:
        if not runs:
            raise SystemExit(f"--only {' '.join(args.only)} names no run; --list shows them.")
        made = [{"machine": m} for r in gather(out).values() if (m := machine_of(r))]
        same_machine(made, machine(), str(out))
        for r in runs:
            if done_file(out, r).exists():
                continue
            print(f"Running {r.id}", flush=True)
            result = {"id": r.id, **execute(r, out, args)}
            done_file(out, r).parent.mkdir(parents=True, exist_ok=True)
            done_file(out, r).write_text(json.dumps(result, indent=2))
    results = gather(out)
    (out / "results.json").write_text(json.dumps(results, indent=2))
    (out / "report.md").write_text(report(results))
    print(report(results))


if __name__ == "__main__":
    main()

"""PatchWAM against LeRobot's ACT and Diffusion Policy, each trained for the same wall-clock time.

    OMP_NUM_THREADS=1 MUJOCO_GL=egl .venv/bin/python -m benchmarks.policy_comparison \
        --output outputs/policy_comparison --budget-minutes 17 --eval-episodes 20
    OMP_NUM_THREADS=1 MUJOCO_GL=egl .venv/bin/python -m benchmarks.policy_comparison --multitask \
        --output outputs/policy_comparison_mt10 --budget-minutes 17 --eval-episodes 20

For every task of ``--tasks`` (default: two easy, two medium and two hard MetaWorld tasks after
LeRobot's difficulty groups, and Fetch pick-and-place) it records the scripted expert's
demonstrations once (``--episodes``, ``--image-size``, action noise 0.1) and fits PatchWAM's PCA
frame codec to them (``--patch-size``); trains PatchWAM (``configs/demo_drawer_open.json``'s policy),
ACT and Diffusion Policy (settings in ``PEERS``), one run per ``--seeds`` each (``--peer-seeds``
gives the peers others; the first table gave them seed 0 alone), with ``--settings SWEEP_JSON``
every model in the setting ``benchmarks/tuning_sweep.py`` chose for it and ``--peer-flags`` on top,
with ``lerobot-train``, each for ``--budget-minutes`` of wall clock on one core
(``harness/training.py``: a large ``--steps``, a checkpoint every ``SAVE_EVERY`` updates, stopped
when the time is spent; the last complete checkpoint is the model); and evaluates each with
``lerobot-eval`` on the same seeds (``--eval-seed``, default ``TABLE_SEED``: 7000, +1, ..., used by
no tuning) for an episode length of the task's longest demonstration plus 50%
(``evaluation_episode_length``). ``--eval-every-minutes`` also evaluates the checkpoint reached at
every such mark, for a learning curve against wall clock (on the first ``--curve-eval-episodes`` of
those seeds: PatchWAM's evaluation costs several times ACT's).

An entry of ``--tasks`` that names a set of tasks, such as ``libero_object``, is one dataset and one
policy per model and seed for all its tasks, evaluated on each. LIBERO runs in its own environment
(``make libero``) with LeRobot's ``libero`` env: both views recorded (agent and wrist), PatchWAM
composing them side by side as the paper does on LIBERO, ACT and Diffusion Policy taking them as two
cameras, each episode's scene drawn by LIBERO's placement sampler from its seed (the recordings' seeds
start at 0, the table's at 7000), for LeRobot's step limit of the suite; the zero action is not run
there (``harness/evaluation.zero_action``):

    MUJOCO_GL=egl OMP_NUM_THREADS=1 .venv-libero/bin/python -m benchmarks.policy_comparison \
        --tasks libero_object --output outputs/policy_comparison_libero --settings SWEEP_JSON

``--multitask`` records all of MT10 into one dataset, trains one PatchWAM per seed and one ACT on
it, evaluates each on every MT10 task, and evaluates PatchWAM a second time with every episode given
the next MT10 task's instruction (``--env.task_description_override``): how much success depends on
the instruction. ACT takes no instruction, so it has no such row. The told-task check: the drawer
and window tasks are evaluated again from a scene with the drawer or window half open
(``--env.start_halfway``), where opening and closing can both be done, told their own instruction
(both models) and their partner's (``PARTNER``; PatchWAM): a policy that follows its instruction
does the told task there, one that ignores it does the same thing either way.

It writes ``results.json`` and ``results.md``: success with 95% Wilson intervals per run and pooled
over tasks and seeds; PatchWAM minus each peer per task and pooled, with a 95% interval from a
bootstrap over training runs and their episodes and what it supports (ahead, behind, no detectable
difference); updates, training and evaluation time, saved parameters, and the final checkpoint's
chunk latency at batch 1, measured in this process on one thread; and, with
``--eval-every-minutes``, ``learning_curves.png``. Each row keeps its final evaluation's episodes
(seed, success, highest and summed reward), the ``lerobot-train`` command and the machine that made
it, so ``--report-only --from RESULTS_JSON`` rebuilds the tables from the file alone.
The rerun rule, the tuning sweep's: a run is redone only if it crashed, shared its core with another
heavy process (one training per core, nothing beside the two), or was made on a host of another
speed (``--redo GROUP/MODEL_seedN --reason WHY``: the run, its reason and what it had scored are
listed in ``redo.json``, ``results.json`` and the table's last line); a folder refuses new runs on
another kind of machine or a host more than 1.5x faster or slower than its runs' (``same_machine``).
Resumable: recorded data, fitted codecs,
finished trainings and evaluated blocks of 10 episodes are reused; a training that was stopped
before its budget was spent is started again from scratch (a wall-clock budget cannot be resumed).
The tables gather every finished run under ``--output``, so two processes given disjoint ``--tasks``
(one per core) can share one output folder. ``--restore`` reports an earlier ``results.json``'s runs
as finished (a fresh checkout adds runs to a published table); ``--versus`` sets every run beside
the same run of another variant's ``results.json`` (e.g. other ``--peer-flags``). Both are refused
where the file's protocol differs, and ``--restore`` also where its runs trained with other flags
(``--settings``, ``--peer-flags``) than this comparison gives each model.
"""

from __future__ import annotations

import argparse
import json
from argparse import Namespace
from pathlib import Path

from lerobot_patchwam.commands.fit_codec import fit_codec
from lerobot_patchwam.commands.runner import own_process_tmp
from lerobot_patchwam.sim.libero import require_libero
from lerobot_patchwam.sim.record import longest_demonstrations
from lerobot_patchwam.sim.tasks import MT10_TASKS, is_libero, resolve_tasks
from lerobot_patchwam.world_model.scoring import future_frame_metrics

from .harness.comparison_report import (
    finish,
    finished_rows,
    restore,
    run_dir_of,
    same_protocol,
    write_results,
)
from .harness.evaluation import episode_results, eval_dir, evaluated, folder_name
from .harness.machine import machine, same_machine
from .harness.peers import (
    MODELS,
    POLICY_TYPES,
    TASKS,
    description,
    difficulty,
    env_type,
    episode_length,
    parse_flags,
    patchwam_frame,
    recording,
    tuned_flags,
    upsample_of,
)
from .harness.rerun import redo
from .harness.stats import wilson_interval
from .harness.training import train

TABLE_SEED = 7000  # the evaluation seeds of the comparison's table: 7000-7019, used by no tuning
# ``--world-model``: the held-out episodes PatchWAM's future frames are scored on, recorded as the
# demo records its own (seeds 100000+, no action noise), beside the training data
HELDOUT_EPISODES, HELDOUT_SEED = 5, 100_000
# MT10's tasks that share an object: in a scene with it half open (``--env.start_halfway``) either can
# be done, so a policy told its partner's instruction there shows whether it does the told task.
PARTNER = {
    "drawer-open-v3": "drawer-close-v3",
    "drawer-close-v3": "drawer-open-v3",
    "window-open-v3": "window-close-v3",
    "window-close-v3": "window-open-v3",
}


def world_model_scores(run_dir: Path, training: dict, heldout: Path) -> dict[int, dict]:
    """PatchWAM's frame 16 steps ahead at each kept checkpoint (the final one and the learning
    curve's), scored on ``heldout`` against the real frame and against copying the current one, per
    view where there are several (``future_frame_metrics``) -> {update: scores}. Kept in
    ``world_model.json`` as each is scored, so a resumed run scores none twice; the final
    checkpoint's predictions beside the real frames in ``future_frames.png``."""
    path = run_dir / "world_model.json"
    done = {int(k): v for k, v in json.loads(path.read_text()).items()} if path.exists() else {}
    checkpoints = training["checkpoints"]
    for c in checkpoints:
        if c["step"] not in done:
            preview = run_dir / "future_frames.png" if c is checkpoints[-1] else None
            done[c["step"]] = future_frame_metrics(
                Path(c["path"]) / "pretrained_model", heldout, preview_path=preview
            )
            path.write_text(json.dumps(done, indent=1))
    return done


def run_model(
    model, seed, data, codec, run_dir, eval_tasks, wrong, args, upsample=1, heldout=None
) -> list[dict]:
    """Train one model, evaluate its final (and curve) checkpoints on each task -> result rows;
    ``upsample``: ``data`` was recorded enlarged by it, and the env shows its frames so;
    ``heldout``: PatchWAM's future frames are scored on these episodes at each checkpoint."""
    training = train(model, data, codec, run_dir, seed, args, task=eval_tasks[0])
    scores = world_model_scores(run_dir, training, heldout) if heldout and model == "PatchWAM" else {}
    longest = longest_demonstrations(data)
    enlarged = (f"--env.upsample={upsample}",) if upsample != 1 else ()
    rows = []
    for i, task in enumerate(eval_tasks):
        env = Namespace(
            task=task,
            env_type=env_type(task),
            image_size=args.image_size * upsample,
            episode_length=episode_length(task, longest[description(task)]),
            cameras=args.cameras,
        )
        conditions = {"own": ()}
        if wrong and model == "PatchWAM":
            other = eval_tasks[(i + 1) % len(eval_tasks)]
            conditions["wrong"] = (f"--env.task_description_override={description(other)}",)
        if wrong and task in PARTNER and PARTNER[task] in eval_tasks:  # the told-task check
            conditions["halfway, own"] = ("--env.start_halfway=true",)
            if model == "PatchWAM":
                told = f"--env.task_description_override={description(PARTNER[task])}"
                conditions["halfway, partner's"] = ("--env.start_halfway=true", told)
        for instruction, extra in conditions.items():
            curve = []
            for k, c in enumerate(training["checkpoints"]):
                last = k == len(training["checkpoints"]) - 1
                episodes = args.eval_episodes if last else args.curve_eval_episodes or args.eval_episodes
                model_dir = Path(c["path"]) / "pretrained_model"
                where = eval_dir(run_dir, task, instruction, c["step"])
                res = evaluated(model_dir, where, env, args, episodes, enlarged + extra)
                curve.append({"minutes": c["elapsed_s"] / 60, "updates": c["step"], **res})
                if c["step"] in scores:
                    curve[-1]["world_model"] = scores[c["step"]]
                print(
                    f"{model} seed {seed} {task} ({instruction} instruction) update {c['step']}: "
                    f"{100 * res['success']:.0f}%",
                    flush=True,
                )
            final = curve[-1]
            final_dir = eval_dir(run_dir, task, instruction, training["checkpoints"][-1]["step"])
            lo, hi = wilson_interval(final["success"] * final["episodes"], final["episodes"])
            rows.append(
                {
                    "task": task,
                    "difficulty": difficulty(task),
                    "model": model,
                    "seed": seed,
                    "instruction": instruction,
                    "episode_length": env.episode_length,
                    "success": final["success"],
                    "episodes": final["episodes"],
                    "ci95": [lo, hi],
                    "updates": training["updates"],
                    "train_s": training["checkpoints"][-1]["elapsed_s"],
                    "eval_s": final["eval_s"],
                    "parameters": training["parameters"],
                    "curve": curve,
                    "per_episode": episode_results(final_dir, final["episodes"], args.eval_seed),
                    "eval_seed": args.eval_seed,
                    "train_command": training.get("command"),
                    "machine": training.get("machine"),
                }
            )
            if "world_model" in final:
                rows[-1]["world_model"] = final["world_model"]
    return rows


def scored(rows: list[dict]) -> dict:
    """What a redone run had scored, for the redo log: per task and instruction its updates and
    per-episode results."""
    keep = ("task", "instruction", "success", "updates", "per_episode")
    return {"rows": [{k: r[k] for k in keep if k in r} for r in rows]}


def task_groups(names: list[str]) -> list[tuple[str, list[str]]]:
    """Each ``--tasks`` entry and the tasks it names (``sim.tasks.resolve_tasks``): a task alone, or
    a set (``libero_object``) whose tasks one policy learns together. LIBERO runs in its own
    environment (``make libero``), MetaWorld and Fetch in the project's: one comparison holds one or
    the other."""
    try:
        groups = [(folder_name(name), resolve_tasks(name)) for name in names]
    except ValueError as e:
        raise SystemExit(f"--tasks: {e}") from None
    kinds = {is_libero(t) for _, tasks in groups for t in tasks}
    if len(kinds) > 1:
        raise SystemExit(
            "--tasks mixes LIBERO with MetaWorld or Fetch: LIBERO runs in its own environment "
            "(.venv-libero), the others in .venv. Compare them in two runs with two --output folders."
        )
    if True in kinds:
        try:
            require_libero("benchmarks.policy_comparison")
        except ValueError as e:
            raise SystemExit(f"--tasks: {e}") from None
    return groups


@own_process_tmp()
def main(argv: list[str] | None = None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--output", type=Path, default=None)
    p.add_argument("--tasks", nargs="+", default=list(TASKS))
    p.add_argument("--multitask", action="store_true", help="one model on MT10, evaluated per task")
    p.add_argument("--models", nargs="+", default=None, choices=MODELS)
    p.add_argument("--episodes", type=int, default=50, help="expert demonstrations per task")
    p.add_argument("--image-size", type=int, default=64, help="recorded (and evaluated) frames, square")
    p.add_argument(
        "--patch-size", type=int, default=8, help="PatchWAM's PCA frame codec: pixels per token side"
    )
    p.add_argument(
        "--token-dim", type=int, default=48, help="PatchWAM's PCA frame codec: components kept per patch"
    )
    p.add_argument("--action-noise", type=float, default=0.1)
    p.add_argument(
        "--cameras",
        default="",
        help="cameras recorded and evaluated (e.g. corner2,gripperPOV: the scene and a wrist view; "
        "PatchWAM composes them as the paper does); default: the env's one camera",
    )
    p.add_argument(
        "--lower-row-height",
        type=int,
        default=None,
        help="with several cameras: the height of PatchWAM's row of the views below the first "
        "(the wrist view; default half of --image-size, the paper's layout)",
    )
    p.add_argument("--budget-minutes", type=float, default=17.0, help="wall clock per training")
    p.add_argument("--eval-every-minutes", type=float, default=None, help="learning-curve spacing")
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="every model's training seeds")
    p.add_argument(
        "--peer-seeds",
        type=int,
        nargs="+",
        default=None,
        help="ACT's and Diffusion Policy's seeds, where they differ from --seeds (the first table gave them seed 0 alone)",
    )
    p.add_argument("--eval-episodes", type=int, default=20)
    p.add_argument(
        "--eval-seed",
        type=int,
        default=TABLE_SEED,
        help=f"first evaluation seed (default {TABLE_SEED}: used by no tuning; the first table used 1000)",
    )
    p.add_argument(
        "--settings",
        type=Path,
        default=None,
        help="a tuning sweep's sweep.json: every model trains and runs the setting the sweep chose for it",
    )
    p.add_argument(
        "--curve-eval-episodes",
        type=int,
        default=None,
        help="episodes at the learning curve's earlier points (default: --eval-episodes); the same first seeds",
    )
    p.add_argument("--peer-flags", nargs="*", default=[], help="MODEL:--key=value (patchwam, act, diffusion)")
    p.add_argument(
        "--world-model",
        action="store_true",
        help="also score PatchWAM's future frame at every checkpoint evaluated (PSNR/SSIM against "
        "copying the current frame, per view) on held-out episodes recorded beside the data",
    )
    p.add_argument(
        "--report-only", action="store_true", help="write the tables of the finished runs, run nothing"
    )
    p.add_argument(
        "--single-task-output",
        type=Path,
        default=Path("outputs/policy_comparison"),
        help="with --multitask: the single-task comparison's --output, whose runs on MT10 tasks the report sets beside the multi-task ones",
    )
    p.add_argument(
        "--from",
        dest="source",
        type=Path,
        default=None,
        help="with --report-only: rebuild the tables from this results.json alone (e.g. a committed one)",
    )
    p.add_argument(
        "--restore",
        type=Path,
        default=None,
        help="an earlier results.json whose runs are reported as finished (not rerun) where --output lacks them",
    )
    p.add_argument(
        "--versus",
        type=Path,
        default=None,
        help="another variant's results.json under the same protocol (e.g. other --peer-flags): "
        "the report sets each run beside the same run there",
    )
    p.add_argument(
        "--redo",
        nargs="+",
        default=[],
        help="GROUP/MODEL_seedN runs to redo (the rerun rule), as under OUTPUT/runs: e.g. drawer-open-v3/ACT_seed1",
    )
    p.add_argument("--reason", default="", help="why --redo: crashed, shared its core, or host speed")
    args = p.parse_args(argv)
    args.flags = parse_flags(args.peer_flags)
    if args.settings:  # the sweep's choice, under any --peer-flags given on top
        chosen = tuned_flags(args.settings, args.budget_minutes)
        args.flags = {t: chosen.get(t, {}) | f for t, f in args.flags.items()}
    args.models = args.models or (["PatchWAM", "ACT"] if args.multitask else list(MODELS))
    default_out = "outputs/policy_comparison" + ("_mt10" if args.multitask else "")
    out = (args.output or Path(default_out)).resolve()
    out.mkdir(parents=True, exist_ok=True)
    if args.versus:  # refused now, not after the first training
        same_protocol(args.versus, args, "--versus")
    if args.restore:
        print(f"Restored {restore(out, args.restore, args)} finished runs from {args.restore}", flush=True)
    if args.source:  # the tables again from a results.json alone, under the arguments it records
        earlier = json.loads(args.source.read_text())
        recorded = Namespace(**(earlier["args"] | {"versus": None}))
        recorded.single_task_output = Path(recorded.single_task_output)
        write_results(
            out, earlier["rows"], recorded, floor=earlier["zero_action"], redo=earlier.get("redo", [])
        )
        print((out / "results.md").read_text())
        return
    for run in args.redo:
        redo(out, run, "rows.json", args.reason, scored)
    if args.report_only:  # the tables of the finished runs (latencies measured where missing)
        for f in (out / "runs").glob("*/*/rows.json"):
            finish(f.parent, json.loads(f.read_text()))
        write_results(out, finished_rows(out), args)
        print((out / "results.md").read_text())
        return
    # one dataset (and codec) per --tasks entry (a set such as libero_object: one policy for its
    # tasks, evaluated on each), or one of all MT10 for --multitask
    groups = [("mt10", list(MT10_TASKS))] if args.multitask else task_groups(args.tasks)
    made = [r for r in finished_rows(out) if r.get("machine")]
    same_machine(made, machine(), str(out))  # refused before any recording or training
    for name, tasks in groups:
        options = {"action_noise": args.action_noise, "cameras": args.cameras}
        data = recording(out / "data" / name, tasks, args.episodes, args.image_size, **options)
        heldout = None
        if args.world_model:
            heldout = recording(
                out / "data" / f"{name}-heldout",
                tasks,
                HELDOUT_EPISODES,
                args.image_size,
                seed=HELDOUT_SEED,
                cameras=args.cameras,
            )
        codec = out / "codec" / name
        if not codec.exists():
            frame = patchwam_frame(args.image_size, args.cameras, tasks[0], args.lower_row_height)
            fit_codec(data, codec, args.patch_size, args.token_dim, **frame._asdict())
        for model in args.models:
            up = upsample_of(model, args.flags[POLICY_TYPES[model]])
            model_data = recording(out / "data" / name, tasks, args.episodes, args.image_size, up, **options)
            for seed in args.seeds if model == "PatchWAM" else args.peer_seeds or args.seeds:
                run_dir = run_dir_of(out, name, model, seed)
                if (run_dir / "restored.json").exists():
                    continue  # reported as it was (``restore``)
                rows = run_model(
                    model, seed, model_data, codec, run_dir, tasks, args.multitask, args, up, heldout
                )
                finish(run_dir, rows)
                write_results(out, finished_rows(out), args)
    print((out / "results.md").read_text())


if __name__ == "__main__":
    main()

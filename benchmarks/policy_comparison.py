"""PatchWAM against LeRobot's ACT and Diffusion Policy, each trained for the same wall-clock time.

    OMP_NUM_THREADS=1 MUJOCO_GL=egl .venv/bin/python -m benchmarks.policy_comparison \
        --output outputs/policy_comparison --budget-minutes 17 --eval-episodes 20
    OMP_NUM_THREADS=1 MUJOCO_GL=egl .venv/bin/python -m benchmarks.policy_comparison --multitask \
        --output outputs/policy_comparison_mt10 --budget-minutes 17 --eval-episodes 20

For every task of ``--tasks`` (default: two easy, two medium and two hard MetaWorld tasks after
LeRobot's difficulty groups, and Fetch pick-and-place) it records the scripted expert's
demonstrations once (``--episodes``, ``--image-size``, action noise 0.1) and fits PatchWAM's PCA
frame codec to them (``--patch-size``); trains PatchWAM (``configs/demo_drawer_open.json``'s policy, one run per ``--seeds``), ACT and
Diffusion Policy (one seed; settings in ``PEERS``, overridable with ``--peer-flags``) with
``lerobot-train``, each for ``--budget-minutes`` of wall clock on one core (``wall_clock.py``: a
large ``--steps``, a checkpoint every ``SAVE_EVERY`` updates, stopped when the time is spent; the
last complete checkpoint is the model); and evaluates each with ``lerobot-eval`` on the same seeds
(``--eval-seed``, +1, ...) for an episode length of the task's longest demonstration plus 50%
(``evaluation_episode_length``). ``--eval-every-minutes`` also evaluates the checkpoint reached at
every such mark, for a learning curve against wall clock (on the first ``--curve-eval-episodes`` of
those seeds: PatchWAM's evaluation costs several times ACT's).

``--multitask`` records all of MT10 into one dataset, trains one PatchWAM per seed and one ACT on
it, evaluates each on every MT10 task, and evaluates PatchWAM a second time with every episode given
the next MT10 task's instruction (``--env.task_description_override``): how much success depends on
the instruction. ACT takes no instruction, so it has no such row.

It writes ``results.json`` and ``results.md`` (success with 95% Wilson intervals per run and pooled
over tasks and seeds, updates, training and evaluation time, saved parameters, and the final
checkpoint's chunk latency at batch 1, measured in this process on one thread) and, with
``--eval-every-minutes``, ``learning_curves.png``. Resumable: recorded data, fitted codecs,
finished trainings and evaluated blocks of 10 episodes are reused; a training that was stopped
before its budget was spent is started again from scratch (a wall-clock budget cannot be resumed).
The tables gather every finished run under ``--output``, so two processes given disjoint ``--tasks``
(one per core) can share one output folder. ``--restore`` reports an earlier ``results.json``'s runs
as finished (a fresh checkout adds runs to a published table); ``--versus`` sets every run beside
the same run of another variant's ``results.json`` (e.g. other ``--peer-flags``). Both are refused
where the file's protocol differs.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import statistics
import time
from argparse import Namespace
from collections import Counter
from pathlib import Path

from lerobot.envs.metaworld import DIFFICULTY_TO_TASKS, TASK_DESCRIPTIONS

from lerobot_patchwam.commands.fit_codec import fit_codec
from lerobot_patchwam.commands.runner import bin_path
from lerobot_patchwam.sim.baselines import zero_action_success
from lerobot_patchwam.sim.record import evaluation_episode_length, longest_demonstrations, record
from lerobot_patchwam.sim.tasks import FETCH_TASKS, MT10_TASKS

from .common import chunk_call, median_time, save_figure, success_axes, wilson_interval
from .compare_controls import EVAL_BLOCK, evaluate
from .wall_clock import train_for

ROOT = Path(__file__).resolve().parents[1]
PATCHWAM_CONFIG = ROOT / "configs" / "demo_drawer_open.json"
# Two easy, two medium and two hard tasks of LeRobot's MetaWorld difficulty groups, and Fetch.
TASKS = (
    "drawer-open-v3",
    "button-press-topdown-v3",
    "basketball-v3",
    "peg-insert-side-v3",
    "pick-place-v3",
    "assembly-v3",
    "FetchPickAndPlace",
)
# What a careful CPU user would pick for 64x64 images, trained from scratch (no pretrained
# backbone); everything else is LeRobot's default. `--peer-flags act:--policy.X=Y` overrides.
PEERS = {
    "ACT": (
        "act",
        {
            "dim_model": 256,
            "n_encoder_layers": 2,
            "n_decoder_layers": 2,
            "dim_feedforward": 1024,
            "chunk_size": 20,
            "n_action_steps": 20,
            "pretrained_backbone_weights": "null",
        },
    ),
    "Diffusion Policy": (
        "diffusion",
        {
            "down_dims": "[256,512,1024]",
            "horizon": 16,
            "n_action_steps": 8,
            "noise_scheduler_type": "DDIM",
            "num_inference_steps": 10,
            "crop_shape": "null",
            "pretrained_backbone_weights": "null",
        },
    ),
}
MODELS = ("PatchWAM", *PEERS)
# Updates between checkpoints: the stop loses at most this many updates. On a busy 2-core machine
# ACT did about 2 updates/s and Diffusion Policy 0.5; `--peer-flags diffusion:--save_freq=N` changes one.
SAVE_EVERY = {"PatchWAM": 50, "ACT": 100, "Diffusion Policy": 50}
MAX_STEPS = 10_000_000  # "train until stopped"; LeRobot's schedules then see a very long run


def difficulty(task: str) -> str:
    if task in FETCH_TASKS:
        return "fetch"
    return next((g for g, tasks in DIFFICULTY_TO_TASKS.items() if task in tasks), "-")


def env_type(task: str) -> str:
    return "patchwam_fetch" if task in FETCH_TASKS else "patchwam_metaworld"


def parse_flags(flags: list[str]) -> dict[str, dict[str, str]]:
    """``MODEL:--policy.X=Y`` (MODEL: patchwam, act, diffusion) -> {policy type: {"policy.X": "Y"}}."""
    types = {"patchwam": "patchwam", **{t: t for t, _ in PEERS.values()}}
    out: dict[str, dict[str, str]] = {t: {} for t in types}
    for flag in flags:
        model, sep, rest = flag.partition(":")
        if not sep or model not in types or not rest.startswith("--") or "=" not in rest:
            raise SystemExit(
                f"Bad --peer-flags entry {flag!r}: write MODEL:--key=value with MODEL one of {', '.join(types)}."
            )
        key, value = rest[2:].split("=", 1)
        out[model][key] = value
    return out


def train_command(model: str, data: Path, codec: Path, run_dir: Path, seed: int, args) -> list[str]:
    """``lerobot-train`` flags of one model (a dict, so that ``--peer-flags`` replaces a default)."""
    flags: dict[str, str] = {}
    if model == "PatchWAM":
        flags |= {"config_path": str(PATCHWAM_CONFIG), "policy.vae_path": str(codec)}
        flags |= {"policy.image_size": f"[{args.image_size},{args.image_size}]"}
        policy_type = "patchwam"
    else:
        policy_type, fields = PEERS[model]
        flags |= {"policy.type": policy_type, **{f"policy.{k}": str(v) for k, v in fields.items()}}
        flags |= {"policy.device": "cpu", "policy.push_to_hub": "false", "num_workers": "1"}
        flags |= {"log_freq": "50", "wandb.enable": "false"}
    flags |= {
        "dataset.repo_id": f"local/{data.name}",
        "dataset.root": str(data),
        "steps": str(MAX_STEPS),
        "save_freq": str(SAVE_EVERY[model]),
        "batch_size": str(args.batch_size),
        "seed": str(seed),
        "output_dir": str(run_dir / "train"),
    }
    flags |= args.flags[policy_type]
    return [bin_path("lerobot-train"), *(f"--{k}={v}" for k, v in flags.items())]


def saved_parameters(ckpt: Path) -> int:
    """Parameters in the checkpoint's ``model.safetensors`` (PatchWAM's frozen codecs are not saved)."""
    from safetensors import safe_open

    with safe_open(ckpt / "model.safetensors", "pt") as f:
        return sum(math.prod(f.get_slice(k).get_shape()) for k in f.keys())  # noqa: SIM118


def train(model: str, data: Path, codec: Path, run_dir: Path, seed: int, args) -> dict:
    """Train once for the budget (or read back the finished training) -> ``training.json``."""
    done = run_dir / "training.json"
    if done.exists():
        return json.loads(done.read_text())
    shutil.rmtree(run_dir / "train", ignore_errors=True)  # a stopped training starts again
    budget_s = 60 * args.budget_minutes
    every = 60 * args.eval_every_minutes if args.eval_every_minutes else None
    marks = tuple(every * k for k in range(1, math.ceil(budget_s / every))) if every else ()
    print(f"Training {model} (seed {seed}) on {data.name} for {args.budget_minutes} min", flush=True)
    result = train_for(
        train_command(model, data, codec, run_dir, seed, args),
        run_dir / "train.log",
        run_dir / "train" / "checkpoints",
        budget_s,
        marks,
    )
    final = Path(result["checkpoints"][-1]["path"]) / "pretrained_model"
    result |= {"updates": result["checkpoints"][-1]["step"], "parameters": saved_parameters(final)}
    done.write_text(json.dumps(result, indent=2))
    return result


def chunk_latency(ckpt: Path, repeats: int = 5) -> float:
    """Median seconds of one chunk of a checkpoint at batch 1 (an empty queue, then ``select_action``),
    on a random observation of its input shapes, in this process (one thread under the benchmark's
    ``OMP_NUM_THREADS=1``)."""
    import torch
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class

    cfg = PreTrainedConfig.from_pretrained(ckpt)
    policy = get_policy_class(cfg.type).from_pretrained(ckpt).eval()
    obs = {k: torch.rand(1, *f.shape) for k, f in cfg.input_features.items()}
    obs["task"] = ["Pick up the object"]
    return median_time(chunk_call(policy, obs), repeats, warmup=1)


def eval_dir(run_dir: Path, task: str, instruction: str, updates: int) -> Path:
    """Where a checkpoint's evaluation on one task under one instruction condition is kept."""
    return run_dir / f"eval_{task}_{instruction}_{updates}"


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


def percent(success: float, lo: float, hi: float) -> str:
    """A success rate and its interval as the tables write them: ``55% (34-74)``."""
    return f"{100 * success:.0f}% ({100 * lo:.0f}-{100 * hi:.0f})"


def pct(row: dict) -> str:
    """A result row's success and interval as the tables write them."""
    return percent(row["success"], *row["ci95"])


def single_task_rows(single: Path, rows: list[dict], episodes: int) -> list[str]:
    """Table lines: each multi-task model's success on a task beside the single-task runs of the same
    model on that task under ``single`` (another comparison's ``--output``), on the same first
    ``episodes`` evaluation seeds."""
    lines = []
    for r in (r for r in rows if r["instruction"] == "own"):
        for f in sorted(
            (single / "runs" / r["task"]).glob(f"{r['model'].replace(' ', '_')}_seed*/rows.json")
        ):
            mine = json.loads(f.read_text())[0]
            p = block_success(eval_dir(f.parent, r["task"], "own", mine["updates"]), episodes)
            if p is not None:
                interval = wilson_interval(p * episodes, episodes)
                lines.append(
                    f"| {r['task']} | {r['model']} | {pct(r)} | {r['updates']} "
                    f"| {mine['seed']} | {percent(p, *interval)} | {mine['updates']} |"
                )
    return lines


def finish(run_dir: Path, rows: list[dict]) -> None:
    """Writes a run's ``rows.json``: its result rows with the final checkpoint's ``chunk_s`` (measured
    once, kept in ``latency.json``) and median max reward."""
    done = run_dir / "latency.json"
    if not done.exists():
        final = json.loads((run_dir / "training.json").read_text())["checkpoints"][-1]["path"]
        done.write_text(json.dumps({"chunk_s": chunk_latency(Path(final) / "pretrained_model")}))
    rows = [r | json.loads(done.read_text()) for r in rows]
    for r in (r for r in rows if "max_reward" not in r):
        final_eval = eval_dir(run_dir, r["task"], r["instruction"], r["curve"][-1]["updates"])
        r["max_reward"] = median_max_reward(final_eval, r["episodes"])
    (run_dir / "rows.json").write_text(json.dumps(rows, indent=2))


# The settings a restored run must share with this comparison for its rows to sit in the same table.
PROTOCOL = (
    "multitask",
    "episodes",
    "image_size",
    "action_noise",
    "budget_minutes",
    "batch_size",
    "eval_episodes",
    "eval_seed",
)


def run_dir_of(out: Path, group: str, model: str, seed: int) -> Path:
    return out / "runs" / group / f"{model.replace(' ', '_')}_seed{seed}"


def same_protocol(results: Path, args, flag: str) -> dict:
    """An earlier comparison's ``results.json``, refused (``SystemExit`` naming ``flag`` and every
    setting that differs) where its protocol (``PROTOCOL``) is not this comparison's."""
    try:
        earlier = json.loads(results.read_text())
        theirs, _ = earlier["args"], earlier["rows"]  # both must be there
    except (OSError, ValueError, KeyError) as e:
        raise SystemExit(f"{flag} {results}: not a results.json of this benchmark ({e}).") from None
    differ = [
        f"{k} {theirs.get(k)} there, {getattr(args, k)} here"
        for k in PROTOCOL
        if theirs.get(k) != getattr(args, k)
    ]
    if differ:
        raise SystemExit(
            f"{flag} {results}: its runs were made under another protocol ({'; '.join(differ)}); "
            "pass the same settings, or another --output, so that one table holds one protocol."
        )
    return earlier


def versus_lines(other: Path, rows: list[dict], args) -> list[str]:
    """Table lines: every run of this comparison beside the run of the same task, model, seed and
    instruction in ``other`` (another variant's ``results.json`` under the same protocol, e.g. other
    ``--peer-flags``), then both pooled over the runs they share."""
    earlier = same_protocol(other, args, "--versus")
    run = lambda r: (r["task"], r["model"], r["seed"], r["instruction"])  # noqa: E731
    theirs = {run(r): r for r in earlier["rows"]}
    pairs = [(r, theirs[run(r)]) for r in rows if run(r) in theirs]
    lines = [
        f"Against {other} (peer flags there: {' '.join(earlier['args'].get('peer_flags') or []) or 'none'}; "
        f"here: {' '.join(args.peer_flags) or 'none'}):",
        "",
        "| task | model | seed | instruction | here | updates | there | updates | change (points) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r, t in pairs:
        lines.append(
            f"| {r['task']} | {r['model']} | {r['seed']} | {r['instruction']} | {pct(r)} | {r['updates']} "
            f"| {pct(t)} | {t['updates']} | {100 * (r['success'] - t['success']):+.0f} |"
        )
    for model, instruction in dict.fromkeys((r["model"], r["instruction"]) for r, _ in pairs):
        mine = [(r, t) for r, t in pairs if r["model"] == model and r["instruction"] == instruction]
        here, there = pooled([r for r, _ in mine]), pooled([t for _, t in mine])
        change = 100 * (here["success"] - there["success"])
        lines.append(
            f"| pooled ({len(mine)} runs) | {model} | | {instruction} | {pct(here)} | | {pct(there)} | | {change:+.0f} |"
        )
    return lines if pairs else []


def restore(out: Path, results: Path, args) -> int:
    """Writes the rows of an earlier comparison's ``results.json`` (e.g. the committed
    ``benchmarks/results/policy_comparison.json``) under ``out`` as finished runs, where ``out`` has no
    such run: a fresh checkout adds runs to a published table without redoing it. A restored run has no
    checkpoints: it is reported as it was and never trained or evaluated again. Refused where the
    file's protocol (``PROTOCOL``) differs from this comparison's. Returns the runs restored."""
    rows = same_protocol(results, args, "--restore")["rows"]
    runs: dict[Path, list[dict]] = {}
    for r in rows:
        group = "mt10" if args.multitask else r["task"]
        runs.setdefault(run_dir_of(out, group, r["model"], r["seed"]), []).append(r)
    restored = 0
    for run_dir, mine in runs.items():
        if (run_dir / "rows.json").exists() or (run_dir / "training.json").exists():
            continue  # this folder's own run wins
        run_dir.mkdir(parents=True)
        (run_dir / "latency.json").write_text(json.dumps({"chunk_s": mine[0]["chunk_s"]}))
        (run_dir / "restored.json").write_text(json.dumps({"from": str(results)}))
        (run_dir / "rows.json").write_text(json.dumps(mine, indent=2))
        restored += 1
    return restored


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
    summary.write_text(json.dumps(s))
    return s


def description(task: str) -> str:
    if task in FETCH_TASKS:
        from lerobot_patchwam.sim.fetch import DESCRIPTIONS

        return DESCRIPTIONS[task]
    return TASK_DESCRIPTIONS[task]


def run_model(model, seed, data, codec, run_dir, eval_tasks, wrong, args) -> list[dict]:
    """Train one model, evaluate its final (and curve) checkpoints on each task -> result rows."""
    training = train(model, data, codec, run_dir, seed, args)
    longest = longest_demonstrations(data)
    rows = []
    for i, task in enumerate(eval_tasks):
        env = Namespace(
            task=task,
            env_type=env_type(task),
            image_size=args.image_size,
            episode_length=evaluation_episode_length(longest[description(task)]),
        )
        conditions = {"own": ()}
        if wrong and model == "PatchWAM":
            other = eval_tasks[(i + 1) % len(eval_tasks)]
            conditions["wrong"] = (f"--env.task_description_override={description(other)}",)
        for instruction, extra in conditions.items():
            curve = []
            for k, c in enumerate(training["checkpoints"]):
                last = k == len(training["checkpoints"]) - 1
                episodes = args.eval_episodes if last else args.curve_eval_episodes or args.eval_episodes
                model_dir = Path(c["path"]) / "pretrained_model"
                res = evaluated(
                    model_dir, eval_dir(run_dir, task, instruction, c["step"]), env, args, episodes, extra
                )
                curve.append({"minutes": c["elapsed_s"] / 60, "updates": c["step"], **res})
                print(
                    f"{model} seed {seed} {task} ({instruction} instruction) update {c['step']}: "
                    f"{100 * res['success']:.0f}%",
                    flush=True,
                )
            final = curve[-1]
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
                }
            )
    return rows


def zero_action(out: Path, task: str, episode_length: int, args) -> float:
    """The zero action's success on the comparison's evaluation seeds and episode length (the floor a
    success rate is read against), computed once and kept under ``out/zero_action``."""
    done = out / "zero_action" / f"{task}_{args.eval_seed}_{args.eval_episodes}x{episode_length}.json"
    if not done.exists():
        rate = zero_action_success(task, args.image_size, args.eval_episodes, args.eval_seed, episode_length)
        done.parent.mkdir(parents=True, exist_ok=True)
        done.write_text(json.dumps({"success": rate}))
    return json.loads(done.read_text())["success"]


def pooled(rows: list[dict]) -> dict:
    """Success pooled over tasks, every task weighing the same: a task's runs (seeds) are averaged,
    each counting ``1 / runs`` of its episodes, so a model with more seeds on one task does not tilt
    the pool towards it (the seed spread is not in the interval). ``episodes``: those evaluated."""
    runs = Counter(r["task"] for r in rows)
    n = sum(r["episodes"] / runs[r["task"]] for r in rows)
    k = sum(r["success"] * r["episodes"] / runs[r["task"]] for r in rows)
    lo, hi = wilson_interval(k, round(n))
    return {"success": k / n, "episodes": sum(r["episodes"] for r in rows), "ci95": [lo, hi]}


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
    p.add_argument("--budget-minutes", type=float, default=17.0, help="wall clock per training")
    p.add_argument("--eval-every-minutes", type=float, default=None, help="learning-curve spacing")
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="PatchWAM's training seeds")
    p.add_argument("--peer-seed", type=int, default=0, help="ACT's and Diffusion Policy's seed")
    p.add_argument("--eval-episodes", type=int, default=20)
    p.add_argument("--eval-seed", type=int, default=1000)
    p.add_argument(
        "--curve-eval-episodes",
        type=int,
        default=None,
        help="episodes at the learning curve's earlier points (default: --eval-episodes); the same first seeds",
    )
    p.add_argument("--peer-flags", nargs="*", default=[], help="MODEL:--key=value (patchwam, act, diffusion)")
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
    args = p.parse_args(argv)
    args.flags = parse_flags(args.peer_flags)
    args.models = args.models or (["PatchWAM", "ACT"] if args.multitask else list(MODELS))
    default_out = "outputs/policy_comparison" + ("_mt10" if args.multitask else "")
    out = (args.output or Path(default_out)).resolve()
    out.mkdir(parents=True, exist_ok=True)
    if args.versus:  # refused now, not after the first training
        same_protocol(args.versus, args, "--versus")
    if args.restore:
        print(f"Restored {restore(out, args.restore, args)} finished runs from {args.restore}", flush=True)
    if args.report_only:  # the tables of the finished runs (latencies measured where missing)
        for f in (out / "runs").glob("*/*/rows.json"):
            finish(f.parent, json.loads(f.read_text()))
        write_results(out, finished_rows(out), args)
        print((out / "results.md").read_text())
        return
    # one dataset (and codec) per task, or one of all MT10 for --multitask
    groups = [("mt10", list(MT10_TASKS))] if args.multitask else [(t, [t]) for t in args.tasks]
    for name, tasks in groups:
        data, codec = out / "data" / name, out / "codec" / name
        if not data.exists():
            record(tasks, data, args.episodes, args.image_size, action_noise=args.action_noise)
        if not codec.exists():
            fit_codec(data, codec, patch_size=args.patch_size, token_dim=args.token_dim)
        for model in args.models:
            for seed in args.seeds if model == "PatchWAM" else [args.peer_seed]:
                run_dir = run_dir_of(out, name, model, seed)
                if (run_dir / "restored.json").exists():
                    continue  # reported as it was (``restore``)
                finish(run_dir, run_model(model, seed, data, codec, run_dir, tasks, args.multitask, args))
                write_results(out, finished_rows(out), args)
    print((out / "results.md").read_text())


def finished_rows(out: Path) -> list[dict]:
    """The rows of every evaluated run under ``out`` (also those of another process running other
    tasks into the same folder), in the order of ``TASKS``/MT10, ``MODELS`` and seed."""
    rows = [r for f in (out / "runs").glob("*/*/rows.json") for r in json.loads(f.read_text())]
    order = {t: i for i, t in enumerate(dict.fromkeys((*TASKS, *MT10_TASKS)))}
    return sorted(
        rows,
        key=lambda r: (order.get(r["task"], len(order)), r["task"], MODELS.index(r["model"]), r["seed"]),
    )


def write_results(out: Path, rows: list[dict], args) -> None:
    models = {}
    names = list(dict.fromkeys(r["model"] for r in rows))
    # pooled over the tasks every model has finished, so that the pools compare like with like
    common = (
        set.intersection(*({r["task"] for r in rows if r["model"] == m} for m in names)) if rows else set()
    )
    for model in names:
        for instruction in ("own", "wrong"):
            mine = [
                r
                for r in rows
                if r["model"] == model and r["instruction"] == instruction and r["task"] in common
            ]
            if mine:
                models[f"{model}, {instruction} instruction" if args.multitask else model] = pooled(mine) | {
                    "mean_updates": sum(r["updates"] for r in mine) / len(mine),
                    "mean_train_s": sum(r["train_s"] for r in mine) / len(mine),
                    "parameters": mine[0]["parameters"],
                }
    lengths = {r["task"]: r["episode_length"] for r in rows}
    floor = {t: zero_action(out, t, n, args) for t, n in lengths.items()}
    settings = {k: v for k, v in vars(args).items() if k != "flags"} | {"output": str(out)}
    (out / "results.json").write_text(
        json.dumps(
            {
                "args": settings,
                "peers": PEERS,
                "save_every": SAVE_EVERY,
                "pooled": models,
                "zero_action": floor,
                "rows": rows,
            },
            indent=2,
            default=str,
        )
    )
    lines = [
        f"{args.budget_minutes} min of wall clock per training on one core, batch {args.batch_size}; "
        f"{args.eval_episodes} evaluation episodes per task from seed {args.eval_seed}; 95% Wilson intervals",
        "",
        "| task | difficulty | model | seed | instruction | success | median max reward | updates | train (min) | eval (min) | saved params | chunk (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        reward = "-" if r.get("max_reward") is None else f"{r['max_reward']:.2f}"
        lines.append(
            f"| {r['task']} | {r['difficulty']} | {r['model']} | {r['seed']} | {r['instruction']} | {pct(r)} | "
            f"{reward} | {r['updates']} | {r['train_s'] / 60:.1f} | {r['eval_s'] / 60:.1f} | {r['parameters']:,} | {r['chunk_s']:.3f} |"
        )
    lines += [
        "",
        f"Pooled over the tasks every model has finished ({', '.join(sorted(common))}; each task weighs the same, its seeds averaged):",
        "",
        "| model | success | episodes | mean updates | saved params |",
        "|---|---|---|---|---|",
    ]
    for name, m in models.items():
        lines.append(
            f"| {name} | {pct(m)} | {m['episodes']} | {m['mean_updates']:.0f} | {m['parameters']:,} |"
        )
    lines += [
        "",
        f"The zero action on the same {args.eval_episodes} seeds and episode lengths (what a task gives for nothing):",
        "",
        "| task | episode length | zero action |",
        "|---|---|---|",
        *(
            f"| {t} | {lengths[t]} | {percent(p, *wilson_interval(p * args.eval_episodes, args.eval_episodes))} |"
            for t, p in floor.items()
        ),
    ]
    if args.multitask:
        lines += [
            "",
            "Wrong instruction (each episode told the next MT10 task's instruction), PatchWAM:",
            "",
            "| task | seed | own | wrong | change (points) |",
            "|---|---|---|---|---|",
        ]
        for r in rows:
            w = next(
                (
                    x
                    for x in rows
                    if x["instruction"] == "wrong"
                    and x["task"] == r["task"]
                    and x["model"] == r["model"]
                    and x["seed"] == r["seed"]
                ),
                None,
            )
            if r["instruction"] == "own" and w is not None:
                lines.append(
                    f"| {r['task']} | {r['seed']} | {pct(r)} | {pct(w)} | "
                    f"{100 * (w['success'] - r['success']):+.0f} |"
                )
        single = single_task_rows(args.single_task_output, rows, args.eval_episodes)
        if single:
            lines += [
                "",
                f"Against the single-task runs in {args.single_task_output} (same model, same first "
                f"{args.eval_episodes} evaluation seeds; updates of the multi-task model are over all its tasks):",
                "",
                "| task | model | multi-task | updates | single-task seed | single-task | updates |",
                "|---|---|---|---|---|---|---|",
                *single,
            ]
    if args.versus:
        lines += ["", *versus_lines(args.versus, rows, args)]
    (out / "results.md").write_text("\n".join(lines) + "\n")
    if any(len(r["curve"]) > 1 for r in rows):
        plot(out / "learning_curves.png", rows)


def plot(path: Path, rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(dict.fromkeys(r["task"] for r in rows))
    fig, axes = plt.subplots(len(tasks), 1, figsize=(6, 2.6 * len(tasks)), squeeze=False)
    for ax, task in zip(axes[:, 0], tasks):
        for r in (r for r in rows if r["task"] == task):
            ax.plot(
                [c["minutes"] for c in r["curve"]],
                [100 * c["success"] for c in r["curve"]],
                marker="o",
                color=f"C{MODELS.index(r['model'])}",  # one colour a model in every panel
                linestyle=":" if r["instruction"] == "wrong" else ("-" if r["seed"] == 0 else "--"),
                label=f"{r['model']} seed {r['seed']}"
                + (" (wrong instr.)" if r["instruction"] == "wrong" else ""),
            )
        ax.set_title(task)
        success_axes(ax, "training wall clock (min)", legend_size=7)
    save_figure(fig, path, dpi=110)


if __name__ == "__main__":
    main()

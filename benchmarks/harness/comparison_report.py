"""The policy comparison's bookkeeping and report: finished runs, the protocol a table holds, restoring
and setting runs beside another variant's, the tables and the learning curves."""

from __future__ import annotations

import json
from pathlib import Path

from lerobot_patchwam.sim.tasks import MT10_TASKS

from .evaluation import block_success, eval_dir, median_max_reward, zero_action
from .peers import MODELS, PEERS, POLICY_TYPES, SAVE_EVERY, TASKS, parse_flags, training_flags
from .plots import save_figure, success_axes
from .rerun import redo_line, redone, restore_log
from .stats import bootstrap_difference, pct, percent, pooled, verdict, wilson_interval
from .timing import chunk_latency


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
    "cameras",
    "lower_row_height",
)
# what a results.json made before the setting existed ran
PROTOCOL_DEFAULTS = {"cameras": "", "lower_row_height": None}


def same_flags(results: Path, earlier: dict, args) -> None:
    """Refused (``SystemExit`` naming each difference) where an earlier comparison's runs trained
    with other ``lerobot-train`` flags than this one gives each model (its ``--settings`` choice under
    its ``--peer-flags``): as the file records them, and as each row's own command ran them."""
    theirs = earlier["args"].get("flags")
    if theirs is None and not earlier["args"].get("settings"):  # from before the flags were kept
        theirs = parse_flags(earlier["args"].get("peer_flags") or [])
    differ = []
    if theirs is not None and theirs != args.flags:
        differ = [
            f"{policy} --{k} {theirs.get(policy, {}).get(k)} there, {mine.get(k)} here"
            for policy, mine in args.flags.items()
            for k in sorted(set(mine) | set(theirs.get(policy, {})))
            if theirs.get(policy, {}).get(k) != mine.get(k)
        ]
    for r in earlier["rows"]:
        ran = set(r.get("train_command") or ())
        flags = training_flags(args, POLICY_TYPES[r["model"]]).items()
        missing = [f"--{k}={v}" for k, v in flags if f"--{k}={v}" not in ran]
        if ran and missing:
            differ.append(f"{r['model']} seed {r['seed']} on {r['task']} ran without {' '.join(missing)}")
    if differ:
        raise SystemExit(
            f"--restore {results}: its runs trained with other settings ({'; '.join(dict.fromkeys(differ))}); "
            "pass the same --settings and --peer-flags, or another --output, so that one table holds one setting."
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
        f"{k} {theirs.get(k, PROTOCOL_DEFAULTS.get(k))} there, {getattr(args, k, PROTOCOL_DEFAULTS.get(k))} here"
        for k in PROTOCOL
        if theirs.get(k, PROTOCOL_DEFAULTS.get(k)) != getattr(args, k, PROTOCOL_DEFAULTS.get(k))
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
    earlier = same_protocol(results, args, "--restore")
    same_flags(results, earlier, args)
    rows = earlier["rows"]
    restore_log(out, earlier.get("redo", []))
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


def finished_rows(out: Path) -> list[dict]:
    """The rows of every evaluated run under ``out`` (also those of another process running other
    tasks into the same folder), in the order of ``TASKS``/MT10, ``MODELS`` and seed."""
    rows = [r for f in (out / "runs").glob("*/*/rows.json") for r in json.loads(f.read_text())]
    order = {t: i for i, t in enumerate(dict.fromkeys((*TASKS, *MT10_TASKS)))}
    return sorted(
        rows,
        key=lambda r: (order.get(r["task"], len(order)), r["task"], MODELS.index(r["model"]), r["seed"]),
    )


def differences(rows: list[dict], reference: str = "PatchWAM") -> dict[str, dict[str, dict]]:
    """``reference`` minus each other model, per task and pooled over the tasks both finished, with
    the two-level bootstrap's 95% interval (``stats.bootstrap_difference``), from the rows'
    per-episode results (own instruction); empty where a row lacks them (runs of the first table)."""
    own = [r for r in rows if r["instruction"] == "own"]
    if not own or any("per_episode" not in r for r in own):
        return {}
    runs = {}
    for r in own:
        runs.setdefault(r["model"], {}).setdefault(r["task"], []).append(
            [float(e["success"]) for e in r["per_episode"]]
        )
    out = {}
    for peer in (m for m in runs if m != reference and reference in runs):
        tasks = [t for t in runs[reference] if t in runs[peer]]
        if tasks:
            per = {t: bootstrap_difference({t: runs[reference][t]}, {t: runs[peer][t]}) for t in tasks}
            out[peer] = per | {"pooled": bootstrap_difference(runs[reference], runs[peer])}
    return out


def difference_lines(diffs: dict[str, dict[str, dict]], reference: str = "PatchWAM") -> list[str]:
    """The differences as a table and, per peer, what the intervals support."""
    if not diffs:
        return []
    peers = list(diffs)
    tasks = list(dict.fromkeys(t for d in diffs.values() for t in d))
    cell = lambda d: f"{100 * d['difference']:+.0f} ({100 * d['ci95'][0]:+.0f} to {100 * d['ci95'][1]:+.0f})"  # noqa: E731
    lines = [
        "",
        f"{reference} minus each peer, success in points, 95% interval from a bootstrap over training runs "
        "and their episodes:",
        "",
        f"| task | {' | '.join(f'{reference} - {p}' for p in peers)} |",
        "|---|" + "---|" * len(peers),
    ]
    for t in tasks:
        lines.append(f"| {t} | {' | '.join(cell(diffs[p][t]) if t in diffs[p] else '-' for p in peers)} |")
    for p in peers:
        by = {}
        for t, d in diffs[p].items():
            if t != "pooled":
                by.setdefault(verdict(d), []).append(t)
        said = "; ".join(f"{v} on {', '.join(ts)}" for v, ts in by.items())
        lines += ["", f"Against {p}: {said}; pooled, {verdict(diffs[p]['pooled'])}."]
    return lines


def batch_sizes(rows: list[dict], args) -> str:
    """Each model's batch as its runs' ``lerobot-train`` commands set it (a setting may choose its own),
    else ``--batch-size``: "8", or "PatchWAM 8, ACT 32" where they differ."""
    sizes = {r["model"]: str(args.batch_size) for r in rows}
    for r in rows:
        for flag in r.get("train_command") or ():
            if flag.startswith("--batch_size="):
                sizes[r["model"]] = flag.split("=", 1)[1]
    if len(set(sizes.values())) > 1:
        return ", ".join(f"{m} {b}" for m, b in sizes.items())
    return next(iter(sizes.values()), str(args.batch_size))


def write_results(
    out: Path, rows: list[dict], args, floor: dict[str, float] | None = None, redo: list[dict] | None = None
) -> None:
    """Writes ``results.json`` and ``results.md`` (and the learning curves) of ``rows``; ``floor``: the
    zero action's success per task where known (from a results file), else computed or read back;
    ``redo``: the runs the rerun rule redid (default: ``out``'s log)."""
    redo = redone(out) if redo is None else redo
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
    floor = floor if floor is not None else {t: zero_action(out, t, n, args) for t, n in lengths.items()}
    settings = vars(args) | {"output": str(out)}
    diffs = differences(rows)
    (out / "results.json").write_text(
        json.dumps(
            {
                "args": settings,
                "peers": PEERS,
                "save_every": SAVE_EVERY,
                "pooled": models,
                "zero_action": floor,
                "differences": diffs,
                "redo": redo,
                "rows": rows,
            },
            indent=2,
            default=str,
        )
    )
    lines = [
        f"{args.budget_minutes} min of wall clock per training on one core, batch {batch_sizes(rows, args)}; "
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
    lines += difference_lines(diffs)
    lines += grasp_lines(rows)
    lines += world_model_lines(rows)
    lines += [
        "",
        f"The zero action on the same {args.eval_episodes} seeds and episode lengths (what a task gives for nothing):",
        "",
        "| task | episode length | zero action |",
        "|---|---|---|",
        *(f"| {t} | {lengths[t]} | {zero_cell(p, args.eval_episodes)} |" for t, p in floor.items()),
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
        lines += told_task_lines(rows)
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
    lines += ["", redo_line(redo)]
    (out / "results.md").write_text("\n".join(lines) + "\n")
    if any(len(r["curve"]) > 1 for r in rows):
        plot(out / "learning_curves.png", rows)


def zero_cell(rate: float | None, episodes: int) -> str:
    if rate is None:  # LIBERO (``evaluation.zero_action``)
        return "not measured (the arm holds still; no task starts done)"
    return percent(rate, *wilson_interval(rate * episodes, episodes))


def told_task_lines(rows: list[dict]) -> list[str]:
    """The told-task check: each drawer or window task from its half-open scene, told its own
    instruction and its partner's. A policy that does the told task succeeds when told its own and
    not when told the partner's."""
    halfway = [r for r in rows if r["instruction"].startswith("halfway")]
    if not halfway:
        return []
    lines = [
        "",
        "Told-task check (the drawer or window half open, so that opening and closing can both be done; "
        "success on the row's task):",
        "",
        "| task | model | seed | told its own | told its partner's | change (points) |",
        "|---|---|---|---|---|---|",
    ]
    for r in halfway:
        if r["instruction"] != "halfway, own":
            continue
        told = next(
            (
                x
                for x in halfway
                if x["instruction"] == "halfway, partner's"
                and (x["task"], x["model"], x["seed"]) == (r["task"], r["model"], r["seed"])
            ),
            None,
        )
        partner = f"{pct(told)} | {100 * (told['success'] - r['success']):+.0f}" if told else "- | -"
        lines.append(f"| {r['task']} | {r['model']} | {r['seed']} | {pct(r)} | {partner} |")
    return lines


def grasp_lines(rows: list[dict]) -> list[str]:
    """Per run, how often the object was grasped and lifted (the env's outcomes, where recorded):
    whether a policy that fails grasps and misplaces or never grasps."""
    recorded = [r for r in rows if any("grasped" in e for e in r.get("per_episode", []))]
    if not recorded:
        return []
    lines = [
        "",
        "Grasps (MetaWorld's `grasp_success` at some step; lifted: the object 3 cm or more above its start):",
        "",
        "| task | model | seed | success | grasped | lifted | grasped, not succeeded |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in recorded:
        eps = [e for e in r["per_episode"] if "grasped" in e]
        n = len(eps)
        grasped = sum(bool(e["grasped"]) for e in eps)
        lifted = sum(bool(e["lifted"]) for e in eps if e["lifted"] is not None)
        missed = sum(bool(e["grasped"]) and not e["success"] for e in eps)
        lines.append(
            f"| {r['task']} | {r['model']} | {r['seed']} | {sum(e['success'] for e in eps)}/{n} | "
            f"{grasped}/{n} | {lifted}/{n} | {missed}/{n} |"
        )
    return lines


def world_model_lines(rows: list[dict]) -> list[str]:
    """PatchWAM's future frame at each scored checkpoint of each run (``--world-model``): PSNR / SSIM
    sampled as the policy samples, by the mean path, and of copying the current frame; with several
    cameras, each view's mean path against its copy. A run evaluated on several tasks (or
    instructions) is listed once: its checkpoints are scored once."""
    runs, seen = [], set()
    for r in rows:
        key = (r["model"], r["seed"], json.dumps(r.get("train_command")))
        if any("world_model" in c for c in r.get("curve", [])) and key not in seen:
            seen.add(key)
            runs.append(r)
    if not runs:
        return []
    lines = [
        "",
        "PatchWAM's frame 16 steps ahead on held-out episodes, PSNR (dB) / SSIM (the copy: the current frame):",
        "",
        "| task | seed | minutes | updates | sampled | mean path | copy | per view: mean path (copy) |",
        "|---|---|---|---|---|---|---|---|",
    ]

    def pair(s: dict, name: str) -> str:
        return f"{s[name + '_psnr']:.2f} / {s[name + '_ssim']:.3f}"

    for r in runs:
        for c in (c for c in r["curve"] if "world_model" in c):
            s = c["world_model"]
            views = "; ".join(
                f"{v}: {pair(x, 'mean_path')} ({pair(x, 'copy')})" for v, x in s.get("views", {}).items()
            )
            lines.append(
                f"| {r['task']} | {r['seed']} | {c['minutes']:.0f} | {c['updates']} | {pair(s, 'sampled')} | "
                f"{pair(s, 'mean_path')} | {pair(s, 'copy')} | {views or '-'} |"
            )
    return lines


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

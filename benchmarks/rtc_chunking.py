"""Real-time chunking (``core/realtime.py``): what it costs per chunk, and what it does on a robot
whose next chunk arrives ``d`` control steps late.

    OMP_NUM_THREADS=1 .venv/bin/python -m benchmarks.rtc_chunking cost --output outputs/rtc
    OMP_NUM_THREADS=1 MUJOCO_GL=egl .venv/bin/python -m benchmarks.rtc_chunking robot \\
        --checkpoint outputs/demo/train/checkpoints/last/pretrained_model --output outputs/rtc

``cost``: one chunk at batch 1 with and without RTC guidance (a leftover of the execution horizon,
delay 4), for K = 2, 5, 10 and both prefix modes, on the ``cpu-small`` preset at 64x64 with
MetaWorld's sizes (random weights: the time does not depend on them). The calls are interleaved, so
a shared machine's load falls on both alike; the ratio is what is reported. It also times the
guidance alone (LeRobot's ``denoise_step`` around a velocity that is already computed).

``robot``: a checkpoint on the MetaWorld task it was trained on, driven on a simulated clock the way
LeRobot's RTC engine drives a robot (``lerobot/rollout/inference/rtc.py``), without its threads so
that the delay is exactly ``d`` steps: a new chunk is requested from the current observation when
``16 - s`` actions are left in the queue (LeRobot's ``queue_threshold``; every ``s = 8`` steps), the
robot goes on executing the old chunk for ``d`` steps, then LeRobot's ``ActionQueue.merge`` replaces
the queue by the new chunk from its ``d``-th action. ``rtc`` passes the queue's leftover (LeRobot's
``get_left_over``, cut to the execution horizon) as ``prev_chunk_left_over``; ``plain`` does not (the
same schedule without guidance: naive asynchronous chunking). Per mode and delay: the mean action
change ``|a_t - a_{t-1}|`` at chunk boundaries (the first action of a new chunk against the last of
the old) and inside chunks, and task success over the episodes (seeds ``--seed``, +1, ...). Results
go to ``OUTPUT/robot_<mode>_d<d>.json`` per cell; a cell already there is read back (resumable).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from contextlib import nullcontext
from pathlib import Path

import numpy as np
import torch

import lerobot_patchwam  # noqa: F401  (registers the policy types)
from lerobot_patchwam.commands.runner import own_process_tmp

from .chunk_latency import timed_interleaved
from .harness.peers import build, observation

CHUNK, EXEC_INTERVAL = 16, 8


def rtc_config(enabled: bool = True):
    from lerobot.policies.rtc.configuration_rtc import RTCConfig

    return RTCConfig(enabled=enabled, execution_horizon=CHUNK - EXEC_INTERVAL)


# ---------------------------------------------------------------------------------------------
# cost
# ---------------------------------------------------------------------------------------------
def cost(args) -> dict:
    from lerobot.policies.rtc.modeling_rtc import RTCProcessor

    obs = observation(1)
    leftover = torch.randn(CHUNK - EXEC_INTERVAL, 4)
    rows, calls = [], []
    for mode in ("noisy", "clean"):
        for K in (2, 5, 10):
            policy = build("PatchWAM clean" if mode == "clean" else "PatchWAM", K)
            policy.config.rtc_config = rtc_config()
            policy.init_rtc_processor()
            plain = lambda p=policy: p.predict_action_chunk(dict(obs))  # noqa: E731
            guided = lambda p=policy: p.predict_action_chunk(  # noqa: E731
                dict(obs), inference_delay=4, prev_chunk_left_over=leftover
            )
            calls += [(plain, nullcontext), (guided, nullcontext)]
            rows.append({"prefix": mode, "K": K})
    processor = RTCProcessor(rtc_config())
    u, v = torch.randn(1, CHUNK, 48), torch.randn(1, CHUNK, 48)
    tokens = torch.randn(1, CHUNK - EXEC_INTERVAL, 48)
    guidance_only = lambda: processor.denoise_step(u, tokens, 4, 0.5, lambda x: v)  # noqa: E731
    calls.append((guidance_only, nullcontext))
    times = timed_interleaved(calls, args.repeats)
    for i, row in enumerate(rows):
        (p50, p90), (g50, g90) = times[2 * i], times[2 * i + 1]
        row.update(plain_p50_s=p50, plain_p90_s=p90, rtc_p50_s=g50, rtc_p90_s=g90, ratio_p50=g50 / p50)
    return {"rows": rows, "guidance_alone_p50_s": times[-1][0], "repeats": args.repeats}


# ---------------------------------------------------------------------------------------------
# robot
# ---------------------------------------------------------------------------------------------
def episode(policy, pre, post, env, seed: int, delay: int, rtc: bool, length: int) -> dict:
    """One episode on the simulated clock; returns the executed actions, the boundary steps, success."""
    from lerobot.envs.utils import preprocess_observation
    from lerobot.policies.rtc import ActionQueue
    from lerobot.rollout.inference.rtc import _normalize_prev_actions_length

    def infer(raw, leftover):
        batch = preprocess_observation({k: v[None] for k, v in raw.items()})
        batch["task"] = [env.task_description]
        batch = pre(batch)
        chunk = policy.predict_action_chunk(
            batch, inference_delay=delay, prev_chunk_left_over=leftover if rtc else None
        )
        return chunk[0].clone(), post(chunk)[0]

    raw, _ = env.reset(seed=seed)
    policy.reset()
    queue = ActionQueue(rtc_config())
    queue.merge(*infer(raw, None), 0)  # the first chunk: the robot waits for it
    pending, actions, boundaries, success = None, [], [], False
    for t in range(length):
        if pending is not None and t == pending[0]:
            queue.merge(pending[1], pending[2], delay, pending[3])
            boundaries.append(t)
            pending = None
        if pending is None and queue.qsize() <= CHUNK - EXEC_INTERVAL:  # (at once after a merge at d = 8)
            leftover = queue.get_left_over()
            leftover = _normalize_prev_actions_length(leftover, CHUNK - EXEC_INTERVAL)
            pending = (t + delay, *infer(raw, leftover), queue.get_action_index())
        action = queue.get()
        actions.append(action.numpy())
        raw, _, terminated, truncated, info = env.step(action.numpy())
        success = success or bool(info.get("is_success", False))
        if success or terminated or truncated:
            break
    return {"actions": np.stack(actions), "boundaries": boundaries, "success": success}


def jumps(result: dict) -> tuple[list[float], list[float]]:
    a = result["actions"]
    delta = np.abs(np.diff(a, axis=0)).mean(axis=1)  # delta[t - 1] = |a_t - a_{t-1}|
    at = {t - 1 for t in result["boundaries"] if 0 < t < len(a)}
    return [float(delta[i]) for i in sorted(at)], [float(d) for i, d in enumerate(delta) if i not in at]


def robot(args) -> dict:
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors

    from lerobot_patchwam.sim.metaworld import CheapMetaworldEnv

    cfg = PreTrainedConfig.from_pretrained(args.checkpoint)
    policy = get_policy_class(cfg.type).from_pretrained(args.checkpoint).eval()
    policy.config.rtc_config = rtc_config()
    policy.init_rtc_processor()
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(args.checkpoint))
    env = CheapMetaworldEnv(
        args.task, args.image_size, args.image_size, max_episode_steps=args.episode_length
    )
    cells = {}
    for delay in args.delays:
        for mode in ("plain", "rtc"):
            path = args.output / f"robot_{mode}_d{delay}.json"
            if not path.exists():
                t0 = time.perf_counter()
                inside, boundary, successes = [], [], 0
                for k in range(args.episodes):
                    r = episode(
                        policy, pre, post, env, args.seed + k, delay, mode == "rtc", args.episode_length
                    )
                    b, i = jumps(r)
                    boundary += b
                    inside += i
                    successes += r["success"]
                cell = {
                    "mode": mode,
                    "delay": delay,
                    "episodes": args.episodes,
                    "success": successes / args.episodes,
                    "boundary_jump": float(np.mean(boundary)),
                    "inside_jump": float(np.mean(inside)),
                    "boundaries": len(boundary),
                    "seconds": time.perf_counter() - t0,
                }
                path.write_text(json.dumps(cell, indent=1))
                print(json.dumps(cell))
            cells[f"{mode}_d{delay}"] = json.loads(path.read_text())
    return cells


@own_process_tmp()
def main(argv=None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("part", choices=["cost", "robot"])
    parser.add_argument("--output", type=Path, default=Path("outputs/rtc"))
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--checkpoint", type=Path)
    parser.add_argument("--task", default="drawer-open-v3")
    parser.add_argument("--image-size", type=int, default=64)
    parser.add_argument("--episode-length", type=int, default=150)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--delays", type=int, nargs="+", default=[2, 4, 8])
    args = parser.parse_args(argv)
    args.output.mkdir(parents=True, exist_ok=True)
    if args.part == "robot" and args.checkpoint is None:
        parser.error("`robot` needs --checkpoint (a PatchWAM checkpoint trained on --task)")
    torch.set_num_threads(1)
    result = cost(args) if args.part == "cost" else robot(args)
    result["machine"] = {"cpu": platform.processor() or platform.machine(), "threads": 1}
    (args.output / f"{args.part}.json").write_text(json.dumps(result, indent=1))
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()

"""Async inference's round trip over loopback against the sync rollout's chunk, on one checkpoint.

    OMP_NUM_THREADS=1 MUJOCO_GL=egl .venv/bin/python -m benchmarks.async_roundtrip \\
        --output benchmarks/results/async_roundtrip.json [--checkpoint CKPT]

The round trip is what LeRobot's ``RobotClient`` waits for between sending an observation and
holding its next chunk: serialising the observation of the simulated robot
(``--robot.type=patchwam_metaworld``), gRPC over 127.0.0.1 to ``patchwam-policy-server`` (LeRobot's
server, run with ``--inference_latency=0`` so that it does not sleep to a target latency), the
server's preprocessing, chunk and per-action postprocessing, and the chunk back
(``RobotClient.send_observation``, then ``GetActions``; every observation ``must_go``, so the server
never skips one). The sync chunk is what ``lerobot-rollout --inference.type=sync`` runs when its
queue is empty, in this process: LeRobot's ``SyncInferenceEngine.get_action`` after a reset. Both are
timed round-robin, one of each per round after two warm-up rounds, so that the load of a shared
machine falls on both alike; p50 and p90 over ``--repeats`` rounds. Both sides run torch on the
threads ``OMP_NUM_THREADS`` gives (the server is another process).

Without ``--checkpoint`` it records two 30-step ``drawer-open-v3`` episodes at 32x32 and trains the
``tiny`` preset for 2 steps (a temporary folder, removed at the end).
"""

from __future__ import annotations

import argparse
import json
import os
import pickle  # nosec: LeRobot's own transport
import platform
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from lerobot_patchwam.commands.runner import own_process_tmp

from .harness.tiny import lerobot_train, train_args

CAMERA_KEY = "observation.images.corner2"


def tiny_checkpoint(root: Path) -> Path:
    """A tiny PatchWAM trained 2 steps on two recorded MetaWorld episodes."""
    from lerobot_patchwam.sim.record import record

    record("drawer-open-v3", root / "data", episodes=2, image_size=32, max_steps=30, successful_only=False)
    lerobot_train(*train_args(root / "data", root / "train"))
    return root / "train" / "checkpoints" / "last" / "pretrained_model"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(port: int, rename_map: dict, workdir: Path) -> subprocess.Popen:
    command = [
        str(Path(sys.executable).parent / "patchwam-policy-server"),
        "--host=127.0.0.1",
        f"--port={port}",
        "--inference_latency=0",
        f"--rename_map={json.dumps(rename_map)}",
    ]
    log = (workdir / "server.out").open("w")
    server = subprocess.Popen(command, cwd=workdir, stdout=log, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline:
        if server.poll() is not None:
            raise RuntimeError(
                f"patchwam-policy-server stopped:\n{(workdir / 'server.out').read_text()[-3000:]}"
            )
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return server
        time.sleep(0.2)
    server.kill()
    raise RuntimeError("patchwam-policy-server did not listen within 300 s")


def measure(ckpt: Path, repeats: int, workdir: Path) -> dict:
    import torch
    from lerobot.async_inference.configs import RobotClientConfig
    from lerobot.async_inference.helpers import TimedObservation
    from lerobot.async_inference.robot_client import RobotClient
    from lerobot.configs import FeatureType
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors
    from lerobot.rollout.inference.sync import SyncInferenceEngine
    from lerobot.transport import services_pb2
    from lerobot.utils.feature_utils import build_dataset_frame, hw_to_dataset_features

    from lerobot_patchwam.sim.config_metaworld_robot import PatchWAMMetaworldRobotConfig

    cfg = PreTrainedConfig.from_pretrained(ckpt)
    camera = next(k for k, ft in cfg.input_features.items() if ft.type is FeatureType.VISUAL)
    height, width = cfg.input_features[camera].shape[-2:]
    rename_map = {CAMERA_KEY: camera} if camera != CAMERA_KEY else {}
    robot_cfg = PatchWAMMetaworldRobotConfig(
        observation_height=height, observation_width=width, calibration_dir=workdir / "calibration"
    )
    port = free_port()
    server = start_server(port, rename_map, workdir)
    client = None
    try:
        client_cfg = RobotClientConfig(
            policy_type=cfg.type,
            pretrained_name_or_path=str(ckpt),
            robot=robot_cfg,
            actions_per_chunk=cfg.n_action_steps,
            task="Open a drawer",
            server_address=f"127.0.0.1:{port}",
        )
        client = RobotClient(client_cfg)  # connects the simulated robot
        if not client.start():
            raise RuntimeError(
                f"the policy server refused the client:\n{(workdir / 'server.out').read_text()}"
            )
        raw = {**client.robot.get_observation(), "task": client_cfg.task}

        # the sync rollout's chunk: LeRobot's engine on the same checkpoint, as lerobot-rollout builds it
        policy = get_policy_class(cfg.type).from_pretrained(ckpt).eval()
        pre, post = make_pre_post_processors(
            cfg,
            pretrained_path=str(ckpt),
            preprocessor_overrides={
                "device_processor": {"device": "cpu"},
                "rename_observations_processor": {"rename_map": rename_map},
            },
        )
        features = {
            **hw_to_dataset_features(client.robot.observation_features, "observation"),
            **hw_to_dataset_features(client.robot.action_features, "action"),
        }
        engine = SyncInferenceEngine(
            policy, pre, post, features, list(client.robot.action_features), client_cfg.task, "cpu", "sim"
        )
        frame = build_dataset_frame(features, raw, prefix="observation")

        def round_trip(step: int) -> float:
            obs = TimedObservation(timestamp=time.time(), observation=raw, timestep=step, must_go=True)
            t = time.perf_counter()
            client.send_observation(obs)
            reply = client.stub.GetActions(services_pb2.Empty())
            chunk = pickle.loads(reply.data)  # nosec
            elapsed = time.perf_counter() - t
            if len(chunk) != cfg.n_action_steps:
                raise RuntimeError(f"the server sent {len(chunk)} actions, not {cfg.n_action_steps}")
            return elapsed

        def sync_chunk() -> float:
            engine.reset()  # an empty queue: the next call runs a whole chunk
            t = time.perf_counter()
            engine.get_action(dict(frame))
            return time.perf_counter() - t

        times = {"async_round_trip": [], "sync_chunk": []}
        for r in range(repeats + 2):
            a, s = round_trip(r), sync_chunk()
            if r >= 2:
                times["async_round_trip"].append(a)
                times["sync_chunk"].append(s)
    finally:
        if client is not None:
            client.stop()  # disconnects the robot, closes the channel
        server.terminate()
        server.wait(timeout=30)
    stats = {
        k: {"p50_s": float(np.percentile(v, 50)), "p90_s": float(np.percentile(v, 90))}
        for k, v in times.items()
    }
    stats["async_over_sync_p50"] = stats["async_round_trip"]["p50_s"] / stats["sync_chunk"]["p50_s"]
    stats["overhead_p50_s"] = stats["async_round_trip"]["p50_s"] - stats["sync_chunk"]["p50_s"]
    return {
        "checkpoint": str(ckpt),
        "policy": {"type": cfg.type, "preset": getattr(cfg, "preset", None), "image": [height, width]},
        "chunk": cfg.n_action_steps,
        "repeats": repeats,
        "torch_threads": torch.get_num_threads(),
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "date": time.strftime("%Y-%m-%d"),
        **stats,
    }


@own_process_tmp()
def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", type=Path, default=None, help="a checkpoint folder (default: a tiny one)")
    p.add_argument("--repeats", type=int, default=30)
    p.add_argument("--output", type=Path, default=Path("benchmarks/results/async_roundtrip.json"))
    args = p.parse_args(argv)
    output, here = args.output.resolve(), Path.cwd()
    with tempfile.TemporaryDirectory(prefix="async-roundtrip-") as tmp:
        workdir = Path(tmp)
        ckpt = (args.checkpoint or tiny_checkpoint(workdir)).resolve()
        os.chdir(workdir)  # LeRobot's client and server write ./logs
        try:
            result = measure(ckpt, args.repeats, workdir)
        finally:
            os.chdir(here)
    if args.checkpoint is None:
        result["checkpoint"] = "tiny: 2 drawer-open-v3 episodes of 30 steps at 32x32, 2 training steps"
    output.parent.mkdir(parents=True, exist_ok=True)
    output.write_text(json.dumps(result, indent=1) + "\n")
    for name in ("async_round_trip", "sync_chunk"):
        print(
            f"{name:17s} p50 {result[name]['p50_s'] * 1e3:8.1f} ms   p90 {result[name]['p90_s'] * 1e3:8.1f} ms"
        )
    print(f"async / sync (p50): {result['async_over_sync_p50']:.2f}   -> {output}")


if __name__ == "__main__":
    main()

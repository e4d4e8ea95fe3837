"""The simulated robot ``--robot.type=patchwam_metaworld`` through LeRobot's own deployment paths:
``lerobot-rollout`` (sync inference and real-time chunking) and async inference
(``patchwam-policy-server`` with LeRobot's ``RobotClient``), on a tiny checkpoint trained on a
``patchwam-record`` recording."""

import json
import pickle
import shlex
import socket
import subprocess
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from helpers import BIN, CLI_ENV, cli, free_port, lerobot_train, tiny_policy, tiny_train_args
from lerobot.robots import RobotConfig, make_robot_from_config
from lerobot.utils.errors import DeviceNotConnectedError

from lerobot_patchwam.data.reading import open_dataset
from lerobot_patchwam.sim.config_metaworld_robot import PatchWAMMetaworldRobotConfig
from lerobot_patchwam.sim.metaworld_robot import ACTION_NAMES, CAMERA, STATE_NAMES, PatchWAMMetaworldRobot

TASK, INSTRUCTION, SIZE = "drawer-open-v3", "Open a drawer", 32
RENAME = {"observation.images.corner2": "observation.image"}


def robot_config(tmp_path: Path, **overrides) -> PatchWAMMetaworldRobotConfig:
    # the calibration folder LeRobot's `Robot` creates, out of the user's home
    kw = {"observation_height": SIZE, "observation_width": SIZE, "calibration_dir": tmp_path / "calibration"}
    return PatchWAMMetaworldRobotConfig(**{**kw, **overrides})


def test_importing_the_plugin_registers_the_robot_and_lerobot_finds_its_class(tmp_path):
    assert RobotConfig.get_choice_class("patchwam_metaworld") is PatchWAMMetaworldRobotConfig
    robot = make_robot_from_config(robot_config(tmp_path))  # LeRobot's naming rule finds the class
    assert type(robot) is PatchWAMMetaworldRobot and not robot.is_connected and robot.is_calibrated
    assert robot.observation_features == {**dict.fromkeys(STATE_NAMES, float), CAMERA: (SIZE, SIZE, 3)}
    assert list(robot.action_features) == list(ACTION_NAMES)
    assert all(k.endswith(".pos") for k in [*STATE_NAMES, *ACTION_NAMES])  # what lerobot-rollout keeps
    with pytest.raises(DeviceNotConnectedError):
        robot.get_observation()
    with pytest.raises(ValueError, match="between 1 and 500"):
        robot_config(tmp_path, episode_length=501)


@pytest.mark.slow
def test_the_camera_frame_is_the_env_types_image_and_episodes_reset_with_the_next_seed(tmp_path):
    from lerobot_patchwam.sim.envs import PatchWAMMetaworldEnvConfig

    env_cfg = PatchWAMMetaworldEnvConfig(task=TASK, observation_height=SIZE, observation_width=SIZE)
    env = env_cfg.env_class()(env_cfg.task, **env_cfg.gym_kwargs)  # what --env.type=patchwam_metaworld runs
    robot = make_robot_from_config(robot_config(tmp_path, seed=3, episode_length=2))
    robot.connect()
    try:

        def same(obs, env_obs):
            assert np.array_equal(obs[CAMERA], env_obs["pixels"])  # LeRobot's upright corner2 frame
            assert np.allclose([obs[k] for k in STATE_NAMES], env_obs["agent_pos"])

        env_obs, _ = env.reset(seed=3)
        same(robot.get_observation(), env_obs)
        sent = {"hand_dx.pos": 2.0, "hand_dy.pos": -0.5, "hand_dz.pos": 0.25, "grip_effort.pos": -3.0}
        executed = robot.send_action(sent)
        assert executed == {
            "hand_dx.pos": 1.0,
            "hand_dy.pos": -0.5,
            "hand_dz.pos": 0.25,
            "grip_effort.pos": -1.0,
        }
        env_obs, *_ = env.step(np.array([1.0, -0.5, 0.25, -1.0], dtype=np.float32))
        same(robot.get_observation(), env_obs)
        assert (robot.episode_index, robot.episode_step) == (0, 1)
        robot.send_action(executed)  # the episode's last step: the scene is reset with seed 4
        assert (robot.episode_index, robot.episode_step) == (1, 0)
        same(robot.get_observation(), env.reset(seed=4)[0])
        with pytest.raises(ValueError, match="--return_to_initial_position=false"):
            robot.send_action(dict.fromkeys(STATE_NAMES, 0.0))  # positions, as rollout's return sends
        with pytest.raises(ValueError, match="not finite"):
            robot.send_action({**executed, "hand_dx.pos": float("nan")})
    finally:
        robot.disconnect()
        env.close()
    assert not robot.is_connected


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """A tiny PatchWAM trained 2 steps on 2 recorded MetaWorld episodes of 30 steps, 32x32."""
    from lerobot_patchwam.sim.record import record

    root = tmp_path_factory.mktemp("robot")
    record(
        TASK, root / "data", episodes=2, image_size=SIZE, max_steps=30, successful_only=False, progress=False
    )
    with pytest.MonkeyPatch.context() as mp:
        lerobot_train(mp, *tiny_train_args(root / "data", root / "train", repo_id="local/data"))
    stats = json.loads((root / "data" / "meta" / "stats.json").read_text())["action"]
    # drawer-open's expert never changes its gripper effort: the unnormaliser maps every output of the
    # policy to it, so an action whose last value is not this one was not unnormalised
    assert stats["std"][3] == 0
    return root / "train" / "checkpoints" / "last" / "pretrained_model", stats["mean"][3]


def card_command(ckpt: Path) -> list[str]:
    """The flags of the rollout command the checkpoint's model card gives."""
    card = (ckpt / "README.md").read_text()
    block = card[card.index("lerobot-rollout", card.index("### Run the policy")) :]
    return shlex.split(block[: block.index("```")].replace("\\\n", " "))[1:]


@pytest.mark.slow
@pytest.mark.parametrize("inference", ["sync", "rtc"])
def test_lerobot_rollout_runs_the_model_cards_command_on_the_simulated_robot(checkpoint, tmp_path, inference):
    ckpt, gripper = checkpoint
    flags = card_command(ckpt)
    assert {"--robot.type=patchwam_metaworld", f"--robot.task={TASK}", f"--task={INSTRUCTION}"} <= set(flags)
    assert f"--rename_map={json.dumps(RENAME)}" in flags
    duration, fps = 1, 80
    kept = [f for f in flags if not f.startswith(("--policy.path=", "--strategy.type=", "--duration="))]
    proc = cli(
        "lerobot-rollout",
        *kept,
        f"--policy.path={ckpt}",
        f"--inference.type={inference}",
        f"--duration={duration}",
        "--device=cpu",
        "--play_sounds=false",
        f"--robot.calibration_dir={tmp_path / 'calibration'}",
        # the sentry strategy records what the robot was sent into a LeRobotDataset
        "--strategy.type=sentry",
        "--dataset.repo_id=local/rollout_sim",
        f"--dataset.root={tmp_path / 'rollout'}",
        f"--dataset.fps={fps}",
        "--dataset.video=false",
        "--dataset.push_to_hub=false",
        "--dataset.no_stamp=true",
    )
    # LeRobot's RTC thread logs a failed guided chunk and goes on: none may have failed
    assert "RTC inference error" not in proc.output and "Fatal error in RTC thread" not in proc.output
    ds = open_dataset(tmp_path / "rollout", repo_id="local/rollout_sim")
    assert ds.meta.robot_type == "patchwam_metaworld"
    assert ds.meta.features["action"]["names"] == list(ACTION_NAMES)
    assert ds.meta.features["observation.state"]["names"] == list(STATE_NAMES)
    assert ds.meta.features[f"observation.images.{CAMERA}"]["shape"] == (SIZE, SIZE, 3)
    assert 0 < ds.num_frames <= duration * fps + 1
    actions = np.stack([np.asarray(a) for a in ds.hf_dataset["action"]])
    states = np.stack([np.asarray(s) for s in ds.hf_dataset["observation.state"]])
    assert actions.shape == (ds.num_frames, 4) and np.isfinite(actions).all()
    assert np.all(actions[:, 3] == gripper)  # unnormalised by the checkpoint's postprocessor
    assert not np.allclose(states[0, :3], states[-1, :3])  # the hand moved: the robot took the actions


def wait_for_port(port: int, server: subprocess.Popen, log: Path, timeout: float = 180) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert server.poll() is None, log.read_text()[-3000:]
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise AssertionError(f"the policy server did not listen within {timeout} s:\n{log.read_text()[-3000:]}")


@pytest.mark.slow
def test_the_policy_server_sends_lerobots_robot_client_unnormalised_actions(
    checkpoint, tmp_path, monkeypatch
):
    ckpt, gripper = checkpoint
    monkeypatch.chdir(tmp_path)  # LeRobot's server and client write ./logs
    from lerobot.async_inference.configs import RobotClientConfig
    from lerobot.async_inference.robot_client import RobotClient

    port, log, steps = free_port(), tmp_path / "server.out", 40
    command = [str(BIN / "patchwam-policy-server"), "--host=127.0.0.1", f"--port={port}", "--fps=80"]
    with log.open("w") as out:
        server = subprocess.Popen(
            [*command, f"--rename_map={json.dumps(RENAME)}"],
            cwd=tmp_path,
            env=CLI_ENV,
            stdout=out,
            stderr=out,
        )
    client = receiver = watchdog = None
    try:
        wait_for_port(port, server, log)
        config = RobotClientConfig(
            policy_type="patchwam",
            pretrained_name_or_path=str(ckpt),
            robot=robot_config(tmp_path),
            actions_per_chunk=16,
            chunk_size_threshold=0.5,
            task=INSTRUCTION,
            server_address=f"127.0.0.1:{port}",
            fps=80,
        )
        client = RobotClient(config)
        received, chunks = [], []
        send, aggregate = client.robot.send_action, client._aggregate_action_queues

        def send_action(action):  # what the client gives the robot, then the robot's own step
            received.append(dict(action))
            if len(received) >= steps:
                client.shutdown_event.set()
            return send(action)

        def aggregate_chunk(timed_actions, fn=None):  # each chunk as it arrives from the server
            chunks.append([tuple(a.get_action().shape) for a in timed_actions])
            return aggregate(timed_actions, fn)

        client.robot.send_action, client._aggregate_action_queues = send_action, aggregate_chunk
        assert client.start(), log.read_text()[-3000:]
        receiver = threading.Thread(target=client.receive_actions, daemon=True)
        receiver.start()
        watchdog = threading.Timer(120, client.shutdown_event.set)
        watchdog.start()
        client.control_loop(task=INSTRUCTION)  # LeRobot's loop, stopped after `steps` actions
        assert len(received) >= steps, log.read_text()[-3000:]
        assert chunks and all(shape == (4,) for chunk in chunks for shape in chunk)
        assert {len(chunk) for chunk in chunks} == {16}
        values = np.array([[a[k] for k in ACTION_NAMES] for a in received])
        assert np.isfinite(values).all() and np.allclose(values[:, 3], gripper)  # unnormalised
        server_log = "".join(p.read_text() for p in (tmp_path / "logs").glob("policy_server_*.log"))
        assert "Policy type: patchwam" in server_log
    finally:
        if watchdog is not None:
            watchdog.cancel()
        if client is not None:
            client.shutdown_event.set()
            client.channel.close()
            if receiver is not None:
                receiver.join(timeout=10)
            if client.robot.is_connected:
                client.robot.disconnect()
        server.terminate()
        try:
            server.wait(timeout=20)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()
    assert server.returncode is not None


@pytest.mark.slow
def test_the_policy_server_allows_patchwam_in_lerobots_list_and_refuses_cameras_it_cannot_map(
    checkpoint, tmp_path, monkeypatch
):
    ckpt, _ = checkpoint
    monkeypatch.chdir(tmp_path)  # importing LeRobot's server module writes ./logs
    from lerobot.async_inference import constants
    from lerobot.async_inference.helpers import RemotePolicyConfig
    from lerobot.transport import services_pb2
    from lerobot.utils.feature_utils import hw_to_dataset_features

    from lerobot_patchwam.commands.policy_server import (
        PatchWAMPolicyServerConfig,
        allow_patchwam_policies,
        renaming_policy_server_class,
    )

    assert allow_patchwam_policies() is constants.SUPPORTED_POLICIES  # the list LeRobot's server checks
    assert {"patchwam", "patchwam_dual", "act"} <= set(constants.SUPPORTED_POLICIES)
    robot = PatchWAMMetaworldRobot(robot_config(tmp_path))
    features = hw_to_dataset_features(robot.observation_features, "observation", use_video=False)
    instructions = services_pb2.PolicySetup(
        data=pickle.dumps(RemotePolicyConfig("patchwam", str(ckpt), features, 16, "cpu"))
    )
    context = SimpleNamespace(peer=lambda: "ipv4:127.0.0.1:1")  # the gRPC context, for its log line
    server = renaming_policy_server_class()(PatchWAMPolicyServerConfig())
    with pytest.raises(
        ValueError, match=r"--rename_map='\{\"observation.images.corner2\": \"observation.image\"\}'"
    ):
        server.SendPolicyInstructions(instructions, context)
    assert server.policy is None
    server = renaming_policy_server_class()(PatchWAMPolicyServerConfig(rename_map=RENAME))
    server.SendPolicyInstructions(instructions, context)
    assert server.policy_image_features["observation.images.corner2"].shape == (3, SIZE, SIZE)
    steps = {type(s).__name__: s for s in server.preprocessor.steps}
    assert steps["RenameObservationsProcessorStep"].rename_map == RENAME


def test_the_card_of_a_policy_with_an_environments_camera_says_which_rename_map_a_robot_needs(tmp_path):
    policy = tiny_policy(action_dim=4, state_dim=4, cams=("observation.image",))
    policy.save_pretrained(tmp_path / "ckpt")
    card = (tmp_path / "ckpt" / "README.md").read_text()
    assert "lerobot-rollout" in card
    assert """--rename_map='{"observation.images.<camera_1>": "observation.image"}'""" in card

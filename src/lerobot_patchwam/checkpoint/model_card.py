"""The model card (``README.md``) that a checkpoint folder and a Hub push carry.

LeRobot's own card (its template, card data and tags) with what a PatchWAM user needs on top: the
plugin to install (without it LeRobot stops with "Policy type 'patchwam' is not registered"), the
policy type and preset, the training command, and the evaluation results once they are known
(:func:`add_evaluation`).

LeRobot's "Run the policy on your robot" command is a hardware one (``--robot.port``, OpenCV
cameras). For a policy trained in MetaWorld (the dataset's robot is ``patchwam_metaworld``, or every
task of the dataset is a MetaWorld task's instruction, as in ``patchwam-record`` data) the card
gives the ``lerobot-rollout`` command of the simulated robot the plugin ships instead; for any policy
whose camera is not a robot's ``observation.images.<camera>`` it adds the ``--rename_map`` to pass.
"""

from __future__ import annotations

import json
import shlex
from importlib.resources import files
from pathlib import Path

from huggingface_hub import ModelCard, ModelCardData
from lerobot.configs import FeatureType
from lerobot.utils.constants import OBS_IMAGES

from ..training.checks import training_argv

PLUGIN = "lerobot_policy_patchwam"
_EVAL_START, _EVAL_END = "<!-- patchwam:evaluation -->", "<!-- /patchwam:evaluation -->"
_NO_EVAL = "_No evaluation results have been provided for this policy yet._"
_RUN_HEADING = "### Run the policy on your robot"
SIM_ROBOT, SIM_CAMERA, SIM_FPS = "patchwam_metaworld", f"{OBS_IMAGES}.corner2", 80


def training_command() -> str | None:
    """The command line of this process, when it is ``lerobot-train`` (or ``patchwam-train``)."""
    argv = training_argv()
    return None if argv is None else shlex.join(argv)


def _plugin_section(config, command: str | None) -> str:
    codec = f"`{config.image_codec}`" + (
        " (saved with the weights in `image_codec/`)" if config.image_codec == "pca" else ""
    )
    lines = [
        "",
        "## Install the plugin first",
        "",
        f"`{config.type}` is not one of LeRobot's built-in policies: it comes from the `{PLUGIN}` plugin. "
        f"Without it LeRobot stops with \"Policy type '{config.type}' is not registered\".",
        "",
        "```bash",
        f"pip install {PLUGIN}",
        "```",
        "",
        "| | |",
        "|---|---|",
        f"| Policy type | `{config.type}` (`--policy.type={config.type}`) |",
        f"| Preset | `{config.preset}` |",
        f"| Backbone | `{config.backbone}` ({config.pretrained_backbone or 'random'}) |",
        f"| Image codec | {codec} |",
        f"| Text encoder | `{config.text_encoder}` |",
        f"| Chunk | H = {config.chunk_size}, {config.n_action_steps} executed, {config.num_inference_steps} Euler steps |",
    ]
    if command:
        lines += ["", "Trained with:", "", "```bash", command, "```"]
    return "\n".join(lines) + "\n"


def metaworld_tasks_of(dataset_meta) -> list[str]:
    """The MetaWorld tasks a dataset was recorded in (by their instructions, LeRobot's MetaWorld task
    descriptions), or ``[]`` when any of its tasks is not one."""
    if dataset_meta is None:
        return []
    config = files("lerobot.envs").joinpath("metaworld_config.json").read_text(encoding="utf-8")
    by_description = {d: t for t, d in json.loads(config)["TASK_DESCRIPTIONS"].items()}
    tasks = [str(t) for t in dataset_meta.tasks.index] if dataset_meta.tasks is not None else []
    names = [by_description.get(t) for t in tasks]
    return names if names and all(names) else []


def _camera(config) -> str | None:
    return next((k for k, ft in config.input_features.items() if ft.type is FeatureType.VISUAL), None)


def _rename_map(robot_camera: str, policy_camera: str) -> str:
    return f'--rename_map=\'{{"{robot_camera}": "{policy_camera}"}}\''


def _simulated_robot_section(config, dataset_meta, tasks: list[str]) -> str:
    camera = _camera(config)
    height, width = config.input_features[camera].shape[-2:]
    rename = _rename_map(SIM_CAMERA, camera) if camera != SIM_CAMERA else None
    lines = [
        "lerobot-rollout \\",
        "  --strategy.type=base \\",
        f"  --robot.type={SIM_ROBOT} \\",
        f"  --robot.task={tasks[0]} \\",
        f"  --robot.observation_height={height} \\",
        f"  --robot.observation_width={width} \\",
        f"  --policy.path={config.repo_id or '<hf_user>/<policy_repo_id>'} \\",
        *([f"  {rename} \\"] if rename else []),
        f'  --task="{dataset_meta.tasks.index[0]}" \\',
        f"  --fps={SIM_FPS} \\",
        "  --duration=60 \\",
        "  --return_to_initial_position=false",
    ]
    several = (
        f" It was trained on {len(tasks)} tasks: `--robot.task` is one of {', '.join(tasks)}, and `--task` "
        "its instruction."
        if len(tasks) > 1
        else ""
    )
    notes = (
        f"`--rename_map` gives the robot's camera (`{SIM_CAMERA}`) the name this policy was trained with. "
        if rename
        else ""
    ) + (
        f"`--fps={SIM_FPS}` is MetaWorld's rate (one simulator step per action), and the simulated robot "
        "takes displacements, not positions: hence `--return_to_initial_position=false`."
    )
    intro = (
        f"This policy was trained in MetaWorld: `--robot.type={SIM_ROBOT}` is the simulated robot of the "
        f"`{PLUGIN}` plugin (`pip install '{PLUGIN}[sim]'`), no hardware needed.{several}"
    )
    return "\n".join([_RUN_HEADING, "", intro, "", "```bash", *lines, "```", "", notes, ""])


def _run_section(text: str, config, dataset_meta) -> str:
    """LeRobot's run section, replaced for a MetaWorld policy, or with the rename map it needs."""
    start = text.find(_RUN_HEADING)
    fence = text.find("```bash", start)
    end = text.find("```", fence + len("```bash"))
    if min(start, fence, end) < 0:
        return text  # LeRobot's template changed: keep its section as it is
    end += len("```")
    tasks = metaworld_tasks_of(dataset_meta)
    if tasks or getattr(dataset_meta, "robot_type", None) == SIM_ROBOT:
        if not tasks:  # recorded on the simulated robot with an instruction of the user's
            tasks = ["<metaworld_task>"]
        following = text.find("\n### ", end)
        following = text.find("\n---", end) if following < 0 else following
        return text[:start] + _simulated_robot_section(config, dataset_meta, tasks) + text[following:]
    camera = _camera(config)
    if camera is None or camera.startswith(f"{OBS_IMAGES}."):
        return text
    note = (
        f"\n\nThis policy's camera `{camera}` is not a robot camera's name (LeRobot names them "
        f"`{OBS_IMAGES}.<camera>`): add `{_rename_map(f'{OBS_IMAGES}.<camera_1>', camera)}`."
    )
    return text[:end] + note + text[end:]


def model_card(config, dataset_meta=None, train_cfg=None, command: str | None = None) -> ModelCard:
    """The card of a policy with ``config``; ``dataset_meta`` (``LeRobotDatasetMetadata``) and
    ``train_cfg`` (``TrainPipelineConfig``) fill the dataset and training sections when known."""
    from lerobot.policies.pretrained import _build_card_context  # LeRobot's own card context

    context = _build_card_context(train_cfg, dataset_meta, config.input_features, config.output_features)
    context["policy_repo_id"] = config.repo_id
    context["base_model"] = None
    dataset = (
        dataset_meta.repo_id
        if dataset_meta is not None
        else getattr(getattr(train_cfg, "dataset", None), "repo_id", None)
    )
    card_data = ModelCardData(
        license=config.license or "apache-2.0",
        library_name="lerobot",
        pipeline_tag="robotics",
        tags=sorted(set(config.tags or []) | {"robotics", "lerobot", config.type, "patchwam"}),
        model_name=config.type,
        datasets=dataset,
    )
    template = (
        files("lerobot.templates").joinpath("lerobot_modelcard_template.md").read_text(encoding="utf-8")
    )
    text = str(ModelCard.from_template(card_data, template_str=template, **context))
    anchor = "trained with [LeRobot](https://github.com/huggingface/lerobot)."
    at = text.find(anchor)
    at = at + len(anchor) if at >= 0 else text.find("\n", text.find("# Model Card"))
    text = text[:at] + "\n" + _plugin_section(config, command) + text[at:]
    text = text.replace(_NO_EVAL, f"{_EVAL_START}\n{_NO_EVAL}\n{_EVAL_END}", 1)
    return ModelCard(_run_section(text, config, dataset_meta))


def add_evaluation(card_path: str | Path, overall: dict, where: str, command: str | None = None) -> None:
    """Write ``lerobot-eval``'s results (``eval_info.json``'s ``overall``) into a card's evaluation
    section; ``where`` names the environment and task."""
    card_path = Path(card_path)
    text = card_path.read_text()
    if _EVAL_START not in text:
        raise ValueError(f"{card_path} has no PatchWAM evaluation section to fill.")
    rows = [
        "| Environment | Episodes | Success rate | Mean sum of rewards |",
        "|---|---|---|---|",
        f"| {where} | {overall.get('n_episodes', '?')} | {overall.get('pc_success', float('nan')):.1f}% "
        f"| {overall.get('avg_sum_reward', float('nan')):.3f} |",
    ]
    if command:
        rows += ["", "Evaluated with:", "", "```bash", command, "```"]
    head, rest = text.split(_EVAL_START, 1)
    tail = rest.split(_EVAL_END, 1)[1]
    card_path.write_text(head + _EVAL_START + "\n" + "\n".join(rows) + "\n" + _EVAL_END + tail)

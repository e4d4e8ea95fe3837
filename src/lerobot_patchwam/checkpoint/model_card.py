"""The model card (``README.md``) that a checkpoint folder and a Hub push carry.

LeRobot's own card (its template, card data and tags) with what a PatchWAM user needs on top: the
plugin to install (without it LeRobot stops with "Policy type 'patchwam' is not registered"), the
policy type and preset, the training command, and the evaluation results once they are known
(:func:`add_evaluation`).
"""

from __future__ import annotations

import shlex
from importlib.resources import files
from pathlib import Path

from huggingface_hub import ModelCard, ModelCardData

from ..training.checks import training_argv

PLUGIN = "lerobot_policy_patchwam"
_EVAL_START, _EVAL_END = "<!-- patchwam:evaluation -->", "<!-- /patchwam:evaluation -->"
_NO_EVAL = "_No evaluation results have been provided for this policy yet._"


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
    return ModelCard(text)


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

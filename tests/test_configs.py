"""The ready configs in configs/ parse as lerobot-train configs and pick what they say."""

from pathlib import Path

import draccus
import draccus.utils
import pytest
from lerobot.configs.train import TrainPipelineConfig

import lerobot_policy_patchwam  # noqa: F401  (registers the policy types, as LeRobot's discovery does)

CONFIGS = sorted((Path(__file__).parents[1] / "configs").glob("*.json"))


def test_there_are_configs():
    assert {p.name for p in CONFIGS} >= {
        "demo_drawer_open.json",
        "paper_libero.json",
        "paper_robotwin.json",
        "paper_matched_comparison.json",
    }


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_config_parses_for_lerobot_train(path):
    # a config with the fitted PCA frame codec needs the codec's folder (patchwam-demo fits it)
    args = ["--policy.vae_path=outputs/demo/codec"] if '"pca"' in path.read_text() else []
    cfg = draccus.parse(TrainPipelineConfig, config_path=str(path), args=args)
    assert cfg.policy.type == "patchwam" and cfg.policy.preset in {"paper", "cpu-small"}
    assert cfg.policy.image_size is not None  # the preset filled its fields
    if cfg.policy.preset == "paper":
        assert cfg.policy.pretrained_backbone.startswith("black-forest-labs/FLUX.2-klein")


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_the_learning_rate_decays_over_the_whole_run(path):
    # LeRobot's cosine holds the floor (1e-6) after `scheduler_decay_steps`; a shorter run is scaled
    args = ["--policy.vae_path=outputs/demo/codec"] if '"pca"' in path.read_text() else []
    cfg = draccus.parse(TrainPipelineConfig, config_path=str(path), args=args)
    assert cfg.steps <= cfg.policy.scheduler_decay_steps


def test_a_bad_field_reaches_the_command_line_user_with_its_message():
    # draccus would replace a ValueError by "Couldn't instantiate class"; ConfigError's text gets through
    with pytest.raises(draccus.utils.DecodingError, match="patchwam-fit-codec"):
        draccus.parse(
            TrainPipelineConfig, config_path=str(CONFIGS[0].parent / "demo_drawer_open.json"), args=[]
        )


ROBOTWIN_LAYOUT = [
    ["observation.images.head_camera"],
    ["observation.images.left_camera", "observation.images.right_camera"],
]
# The paper's runs (Section 4.1, Appendix E): dataset, composed image, layout, row heights,
# action normalisation, augmentation, GPUs (the README's `--num_processes`) x batch per GPU = the global
# batch, updates, replanning interval; every evaluation uses K = 10.
LIBERO_LAYOUT = [["observation.images.image", "observation.images.image2"]]
# fmt: off
PAPER_RUNS = {
    # LIBERO: 273,465 frames (HuggingFaceVLA/libero, the four suites without no-ops), 10 epochs of
    # 128 = 10 x ceil(273,465 / 128) = 21,370 updates; replan after 12 of 16 actions
    "paper_libero.json": ("HuggingFaceVLA/libero", (224, 448), LIBERO_LAYOUT, None, "MIN_MAX", "libero",
                          16, 128, 21_370, 12),
    # RoboTwin 2.0 full data (50 clean + 500 randomized per task): 5 epochs = 104,850 updates of 256
    "paper_robotwin.json": ("lerobot/robotwin_unified", (288, 256), ROBOTWIN_LAYOUT, [192, 96], "MEAN_STD",
                            "standard", 32, 256, 104_850, 16),
    # the matched comparison: 41,940 updates of 64 (10 passes over 1 in 20 window starts)
    "paper_matched_comparison.json": ("lerobot/robotwin_unified", (288, 256), ROBOTWIN_LAYOUT, [192, 96],
                                      "MEAN_STD", "standard", 8, 64, 41_940, 16),
}
# fmt: on


@pytest.mark.parametrize("name", sorted(PAPER_RUNS))
def test_paper_configs_hold_the_papers_numbers(name):
    from lerobot_patchwam.core.cameras import check_camera_layout
    from lerobot_patchwam.core.layout import SequenceLayout

    repo_id, image_size, layout, heights, action_norm, augmentation, gpus, batch, steps, replan = PAPER_RUNS[
        name
    ]
    cfg = draccus.parse(TrainPipelineConfig, config_path=str(CONFIGS[0].parent / name), args=[])
    p = cfg.policy
    assert cfg.dataset.repo_id == repo_id and p.preset == "paper" and p.image_codec == "flux2_vae"
    assert p.image_size == image_size and p.camera_layout == layout and p.camera_row_heights == heights
    assert (
        p.normalization_mapping["ACTION"].name == action_norm
        and p.normalization_mapping["VISUAL"].name == "IDENTITY"
    )
    assert p.augmentation == augmentation
    assert gpus * cfg.batch_size == batch and cfg.steps == steps
    assert p.chunk_size == 16 and p.n_action_steps == replan and p.num_inference_steps == 10
    assert p.window_stride == (20 if name == "paper_matched_comparison.json" else 1)  # 1 in 20 windows
    check_camera_layout(layout, image_size, 16, heights)  # the FLUX.2 autoencoder's 16-pixel tiles
    tokens = SequenceLayout(128, (image_size[0] // 16, image_size[1] // 16), 16, "joint").num_frame_tokens
    assert tokens == {(224, 448): 392, (288, 256): 288}[image_size]  # paper: 288 tokens per RoboTwin frame


@pytest.mark.parametrize(
    "flag, value",
    [
        ("time_shift", "0"),
        ("time_shift", "nan"),
        ("loss_weight_future", "-0.5"),
        ("loss_weight_action", "-1"),
        ("action_scale", "0"),
        ("future_scale", "-1"),
        ("chunk_size", "0"),
        ("num_inference_steps", "0"),
        ("optimizer_lr", "0"),
        ("scheduler_warmup_steps", "-1"),
        ("num_attention_heads", "0"),
        ("patch_size", "0"),
    ],
)
@pytest.mark.parametrize("policy_type", ["patchwam", "patchwam_dual"])
def test_a_bad_number_is_refused_at_parse_time_naming_its_flag(policy_type, flag, value):
    args = ["--dataset.repo_id=local/x", f"--policy.type={policy_type}", "--policy.preset=tiny"]
    with pytest.raises(draccus.utils.DecodingError, match=f"--policy.{flag}` must be"):
        draccus.parse(TrainPipelineConfig, args=[*args, f"--policy.{flag}={value}"])


def test_the_dual_experts_own_numbers_are_checked_too():
    args = ["--dataset.repo_id=local/x", "--policy.type=patchwam_dual", "--policy.preset=tiny"]
    for bad in ("--policy.expert_width=0", "--policy.expert_mlp_ratio=-2"):
        with pytest.raises(draccus.utils.DecodingError, match="must be"):
            draccus.parse(TrainPipelineConfig, args=[*args, bad])


def test_both_loss_weights_zero_is_refused():
    args = ["--dataset.repo_id=local/x", "--policy.type=patchwam", "--policy.preset=tiny"]
    zero = ["--policy.loss_weight_future=0", "--policy.loss_weight_action=0"]
    with pytest.raises(draccus.utils.DecodingError, match="nothing would be trained"):
        draccus.parse(TrainPipelineConfig, args=[*args, *zero])

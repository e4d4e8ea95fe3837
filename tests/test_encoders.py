import logging

import pytest
import torch
from helpers import CAM, make_dataset, policy_features, tiny_policy

from lerobot_patchwam.core.cameras import check_camera_layout, compose_cameras
from lerobot_patchwam.core.image_codecs import PatchImageCodec
from lerobot_patchwam.core.text_encoders import HashedWordTextEncoder, TextFeatureCache, WordLlamaTextEncoder
from lerobot_patchwam.patchwam.configuration_patchwam import (
    ConfigError,
    PatchWAMConfig,
    default_camera_layout,
)


def test_patch_codec_is_exactly_invertible_and_sized_by_patch():
    codec = PatchImageCodec(8)
    img = torch.randint(0, 256, (2, 3, 64, 48)).float() / 255
    tokens = codec.encode(img)
    assert tokens.shape == (2, 8 * 6, 192) and codec.token_dim == 192
    assert tokens.min() >= -1 and tokens.max() <= 1
    torch.testing.assert_close(codec.decode(tokens, (8, 6)), img, atol=1e-6, rtol=0)
    # a token is one 8x8 patch: the top-left token holds the top-left pixels only
    img2 = img.clone()
    img2[:, :, 8:, :] = 0
    img2[:, :, :, 8:] = 0
    assert torch.equal(codec.encode(img2)[:, 0], tokens[:, 0])


def test_paper_camera_layout_puts_the_head_camera_above_the_wrists():
    keys = ["head", "left", "right"]
    layout = default_camera_layout(keys)
    assert layout == [["head"], ["left", "right"]]
    images = {k: torch.full((1, 3, 240, 320), float(i)) for i, k in enumerate(keys)}
    out = compose_cameras(images, layout, (288, 256))
    assert out.shape == (1, 3, 288, 256)
    torch.testing.assert_close(out[..., :144, :], torch.zeros(1, 3, 144, 256))
    torch.testing.assert_close(out[..., 144:, :128], torch.ones(1, 3, 144, 128))
    torch.testing.assert_close(out[..., 144:, 128:], torch.full((1, 3, 144, 128), 2.0))


def test_layouts_the_codec_cannot_tile_are_refused():
    with pytest.raises(ValueError, match="multiples of 16"):
        check_camera_layout([["a"]], (100, 256), 16)
    with pytest.raises(ValueError, match="3 cameras"):
        check_camera_layout([["a", "b", "c"]], (64, 64), 8)
    # no token may straddle two cameras: 24-pixel rows, 24-pixel cells
    with pytest.raises(ValueError, match=r"cells of row \['a'\] are 24x64 pixels.*multiple of 16"):
        check_camera_layout([["a"], ["b"]], (48, 64), 16)
    with pytest.raises(ValueError, match="are 144x24 pixels"):
        check_camera_layout([["a"], ["b", "c", "d", "e"]], (288, 96), 16)
    check_camera_layout([["a"], ["b"]], (48, 64), 16, [32, 16])


def test_the_robotwin_image_puts_a_4_3_head_view_above_two_4_3_wrist_views():
    keys = ["head", "left", "right"]
    images = {k: torch.full((2, 3, 480, 640), float(i)) for i, k in enumerate(keys)}
    out = compose_cameras(images, default_camera_layout(keys), (288, 256), [192, 96])
    assert out.shape == (2, 3, 288, 256)
    torch.testing.assert_close(out[..., :192, :], torch.zeros(2, 3, 192, 256))
    torch.testing.assert_close(out[..., 192:, :128], torch.ones(2, 3, 96, 128))
    torch.testing.assert_close(out[..., 192:, 128:], torch.full((2, 3, 96, 128), 2.0))
    check_camera_layout(default_camera_layout(keys), (288, 256), 16, [192, 96])


@pytest.mark.parametrize(
    "heights, match",
    [
        ([192, 64], "sum to 256, not to the `image_size` height 288"),
        ([200, 88], "multiple of 16"),
        ([288], "1 heights"),
    ],
)
def test_row_heights_that_do_not_fit_are_refused(heights, match):
    with pytest.raises(ValueError, match=match):
        check_camera_layout([["head"], ["left", "right"]], (288, 256), 16, heights)


def test_the_config_refuses_row_heights_before_building_anything():
    with pytest.raises(ConfigError, match="sum to 40, but the composed image is 32 pixels high"):
        PatchWAMConfig(preset="tiny", camera_row_heights=[24, 16])
    with pytest.raises(ConfigError, match="positive pixel counts"):
        PatchWAMConfig(preset="tiny", camera_row_heights=[40, -8])
    cams = ("observation.images.head", "observation.images.left", "observation.images.right")
    i, o = policy_features(cams=cams)
    cfg = PatchWAMConfig(preset="tiny", input_features=i, output_features=o, camera_row_heights=[32])
    with pytest.raises(ValueError, match=r"1 heights, but the camera layout .* has 2 rows"):
        cfg.validate_features()
    cfg = PatchWAMConfig(
        preset="tiny", input_features=i, output_features=o, camera_layout=[["observation.images.front"]]
    )
    with pytest.raises(ValueError, match=r"\['observation.images.front'\] that are not among the dataset"):
        cfg.validate_features()


def test_a_policy_composes_with_its_row_heights():
    cams = ("observation.images.head", "observation.images.left", "observation.images.right")
    policy = tiny_policy(cams=cams, hw=(48, 64), image_size=(48, 32), camera_row_heights=[32, 16])
    images = {k: torch.full((1, 3, 48, 64), float(i)) for i, k in enumerate(cams)}
    out = policy._compose(images, None)
    assert out.shape == (1, 3, 48, 32)
    for rows, cols, value in ((slice(0, 32), slice(0, 32), 0.0), (slice(32, 48), slice(0, 16), 1.0)):
        torch.testing.assert_close(out[..., rows, cols], torch.full_like(out[..., rows, cols], value))
    torch.testing.assert_close(out[..., 32:, 16:], torch.full((1, 3, 16, 16), 2.0))
    with pytest.raises(ValueError, match="multiple of 8"):  # the tiny preset's 8-pixel patches
        tiny_policy(cams=cams, image_size=(48, 32), camera_row_heights=[36, 12])


def test_hashed_text_features_distinguish_tasks_and_are_deterministic():
    enc = HashedWordTextEncoder(width=64, max_tokens=8)
    a, b = enc("open the drawer"), enc("close the drawer")
    assert a.shape == (3, 64)
    torch.testing.assert_close(a[1:], b[1:])  # shared words, same features
    assert (a[0] - b[0]).abs().max() > 0.1
    torch.testing.assert_close(HashedWordTextEncoder(64, 8)("open the drawer"), a)
    assert enc("one two three four five six seven eight nine ten").shape[0] == 8


def test_wordllama_features_are_pretrained_sub_word_embeddings_cut_to_nested_widths():
    enc = WordLlamaTextEncoder(width=256, max_tokens=16)
    drawer, close, puck = enc("open the drawer"), enc("close the drawer"), enc("pick up the puck")
    assert drawer.shape == (4, 256)  # sub-words: open, the, dra, wer
    torch.testing.assert_close(drawer[1:], close[1:])  # shared tokens, same features
    # pretrained, not random: the opposite verb on the same object is nearer than another task
    sim = lambda a, b: torch.cosine_similarity(a.mean(0), b.mean(0), dim=0)  # noqa: E731
    assert sim(drawer, close) > 0.5 > sim(drawer, puck) + 0.3
    torch.testing.assert_close(WordLlamaTextEncoder(64, 16)("open the drawer"), drawer[:, :64])
    assert WordLlamaTextEncoder(128, 2)("open the drawer").shape == (2, 128)


def test_a_wordllama_width_it_does_not_have_is_refused_at_parse_time_and_the_policy_runs_with_it():
    with pytest.raises(ConfigError, match=r"text_width.*=100.*--policy.text_width=256"):
        PatchWAMConfig(preset="tiny", text_encoder="wordllama", text_width=100)
    policy = tiny_policy(action_dim=4, state_dim=4, text_encoder="wordllama")
    assert policy.text_features.encoder.width == 64  # the tiny preset's text width
    obs = {
        "observation.state": torch.zeros(1, 4),
        CAM: torch.rand(1, 3, 32, 32),
        "task": ["open the drawer"],
    }
    with torch.no_grad():
        assert policy.predict_action_chunk(obs).shape == (1, policy.config.chunk_size, 4)
    assert not any("text_encoder" in k for k in policy.state_dict())  # frozen, rebuilt from the package


def test_text_cache_encodes_each_instruction_once_and_pads():
    enc = HashedWordTextEncoder(width=16, max_tokens=6)
    calls = []
    counting = lambda text: calls.append(text) or enc(text)  # noqa: E731
    counting.width, counting.tokens = 16, enc.tokens
    cache = TextFeatureCache(counting, max_tokens=6)
    feats, lengths = cache(["push the block", "push the block", "reach"], "cpu")
    feats2, _ = cache(["reach", "push the block"], "cpu")
    assert calls == ["push the block", "reach"]
    assert feats.shape == (3, 6, 16) and lengths.tolist() == [3, 3, 1]
    assert (feats[2, 1:] == 0).all()
    torch.testing.assert_close(feats2[0], feats[2])


LONG = " ".join(["word"] * 20)


def test_an_instruction_longer_than_the_text_slots_is_cut_with_one_warning(caplog):
    policy = tiny_policy()  # 16 text slots
    with caplog.at_level(logging.WARNING):
        a = policy.text_features([LONG + " open the drawer"] * 2, "cpu")[0]
        policy.text_features([LONG + " open the drawer"], "cpu")
        b = policy.text_features([LONG + " close the window"], "cpu")[0]
    torch.testing.assert_close(a[:1], b)  # they differ after word 20: the same features
    cut = [r.message for r in caplog.records if "tokens, but the policy keeps the first 16" in r.message]
    assert len(cut) == 2 and all("--policy.max_text_tokens" in m for m in cut)  # one per instruction
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        policy.text_features(["open the drawer"], "cpu")
    assert not caplog.records


def test_a_dataset_whose_instructions_are_the_same_once_cut_is_refused(tmp_path, caplog):
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
    from lerobot.policies.factory import make_policy

    from lerobot_patchwam.patchwam.configuration_patchwam import PatchWAMConfig

    def meta(root, tasks):
        make_dataset(root, episodes=len(tasks), length=18, tasks=tasks)
        return LeRobotDatasetMetadata("local/tiny", root=root)

    config = lambda: PatchWAMConfig(preset="tiny", device="cpu", push_to_hub=False)  # noqa: E731
    same = meta(tmp_path / "same", [LONG + " open the drawer", LONG + " close the window"])
    with pytest.raises(ValueError, match=r"are the same in their first 16 tokens.*--policy.max_text_tokens"):
        make_policy(config(), ds_meta=same)
    with caplog.at_level(logging.WARNING):
        make_policy(config(), ds_meta=meta(tmp_path / "apart", ["open the drawer " + LONG, "close it"]))
    assert any("tokens, but the policy keeps the first 16" in r.message for r in caplog.records)

"""Load a trained PatchWAM checkpoint, give it one observation from a dataset, and look at what it
predicts: the chunk of actions and the camera frame 16 steps ahead, next to the frame that came.

    python examples/imagine_the_future.py --checkpoint outputs/demo/train/checkpoints/last/pretrained_model \
        --dataset-root outputs/demo/heldout --frame 20 --output future.png
"""

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import torch
from lerobot.policies.factory import make_pre_post_processors

from lerobot_patchwam.data.reading import open_dataset
from lerobot_patchwam.patchwam.modeling_patchwam import PatchWAMPolicy

p = argparse.ArgumentParser()
p.add_argument("--checkpoint", type=Path, required=True)
p.add_argument("--dataset-root", type=Path, required=True)
p.add_argument("--frame", type=int, default=0)
p.add_argument("--output", type=Path, default=Path("future.png"))
args = p.parse_args()

policy = PatchWAMPolicy.from_pretrained(args.checkpoint).eval()
pre, post = make_pre_post_processors(policy.config, pretrained_path=str(args.checkpoint))
dataset = open_dataset(args.dataset_root, policy_config=policy.config)
item = dataset[args.frame]  # every camera at t and t + 16 (the policy's observation_delta_indices)
camera = policy.config.camera_keys[0]

observation = {key: item[key][:1] for key in (*policy.config.camera_keys, "observation.state")}
observation["task"] = [item["task"]]
torch.manual_seed(0)
actions = post(policy.predict_action_chunk(pre(observation)))  # (1, 16, action_dim), in the robot's units
predicted = policy.decode_future()[0]  # (3, H, W) in [0, 1]

print(f"task: {item['task']!r}\nfirst actions of the chunk:\n{actions[0, :4]}")
titles = ("current frame", f"predicted +{policy.config.chunk_size}", f"real +{policy.config.chunk_size}")
real = torch.nn.functional.interpolate(
    item[camera][1:], size=predicted.shape[-2:], mode="bilinear", antialias=True
)[0]
current = torch.nn.functional.interpolate(
    item[camera][:1], size=predicted.shape[-2:], mode="bilinear", antialias=True
)[0]
fig, axes = plt.subplots(1, 3, figsize=(7.5, 2.8))
for ax, image, title in zip(axes, (current, predicted, real), titles, strict=True):
    ax.imshow(image.permute(1, 2, 0).clamp(0, 1).numpy())
    ax.set_title(title, fontsize=9)
    ax.axis("off")
fig.tight_layout()
fig.savefig(args.output, dpi=120)
print(f"wrote {args.output}")

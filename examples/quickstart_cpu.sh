#!/usr/bin/env bash
# The whole loop at a glance, small enough for a laptop CPU (about 10 minutes on 2 cores):
# record expert demonstrations, fit the frame codec, train PatchWAM, evaluate it.
# `make demo` runs the same steps at full size and writes a report.
set -euo pipefail
export OMP_NUM_THREADS=1 MUJOCO_GL=egl
OUT=${1:-outputs/quickstart}

patchwam-record --task drawer-open-v3 --episodes 20 --image-size 64 --action-noise 0.1 --root "$OUT/data"
patchwam-fit-codec --dataset-root "$OUT/data" --output "$OUT/codec"

lerobot-train --config_path=configs/demo_drawer_open.json \
  --dataset.repo_id=local/drawer-open-v3 --dataset.root="$OUT/data" --policy.vae_path="$OUT/codec" \
  --steps=300 --save_freq=300 --output_dir="$OUT/train"

lerobot-eval --policy.path="$OUT/train/checkpoints/last/pretrained_model" --policy.device=cpu \
  --env.type=patchwam_metaworld --env.task=drawer-open-v3 --env.observation_height=64 --env.observation_width=64 \
  --env.episode_length=150 --eval.n_episodes=5 --eval.batch_size=5 --eval.use_async_envs=false \
  --output_dir="$OUT/eval"

"""``patchwam-train``: ``lerobot-train`` that honours ``--policy.window_stride`` (one window start in N).

    patchwam-train --config_path=configs/paper_matched_comparison.json --output_dir=outputs/matched

It takes every ``lerobot-train`` flag and runs LeRobot's own training function; only the sampler keeps
one window start in ``window_stride`` of each episode (``lerobot_patchwam/windows.py``). With a stride
of 1 it is ``lerobot-train``.
"""

# No `from __future__ import annotations`: LeRobot's parser reads the config class from the annotation.
from lerobot.configs import parser
from lerobot.configs.train import TrainPipelineConfig
from lerobot.utils.import_utils import register_third_party_plugins

from ..training.windows import strided_windows


@parser.wrap()
def train(cfg: TrainPipelineConfig) -> None:
    from lerobot.scripts import lerobot_train

    with strided_windows(getattr(cfg.policy, "window_stride", 1)):
        lerobot_train.train(cfg)


def main() -> None:
    register_third_party_plugins()
    train()


if __name__ == "__main__":
    main()

"""One process of ``tests/test_distributed.py`` (started by ``torchrun --nproc_per_node=2``).

Each process builds the same tiny policy with the same global seed, as LeRobot does on every
process, and writes to ``OUT/rank{R}.json``: the noise levels, noise and augmented frames of its training step, and
what happened when rank 1 alone got a non-finite loss.
"""

import json
import sys
from pathlib import Path

import torch
import torch.distributed as dist

sys.path.insert(0, str(Path(__file__).parent))
from helpers import tiny_policy, training_batch


def main(out: Path) -> None:
    dist.init_process_group("gloo")
    rank = dist.get_rank()
    torch.set_num_threads(1)
    policy = tiny_policy(augmentation="standard")
    drawn = {}

    def velocity(text_block, mask, x_ref, x, u, sigma_x, sigma_u=None):
        drawn["sigma"], drawn["u_sigma"] = sigma_x.tolist(), u[0, :2, :4].tolist()
        drawn["x_ref"] = x_ref.sum(dim=(1, 2)).tolist()  # the augmented current frames
        return torch.zeros_like(x), torch.zeros_like(u)

    policy.model.velocity = velocity
    torch.manual_seed(1000)  # LeRobot's set_seed: the same on every process
    policy.forward(training_batch(B=4))
    first = dict(drawn)

    batch = training_batch(B=4)
    if rank == 1:
        batch["action"][0, 0, 0] = float("nan")
    try:
        policy.forward(batch)
        stopped = None
    except FloatingPointError as err:
        stopped = str(err)
    (out / f"rank{rank}.json").write_text(json.dumps({**first, "stopped": stopped}))
    dist.destroy_process_group()


if __name__ == "__main__":
    main(Path(sys.argv[1]))

"""The wall-clock schedule: its curve, its registration with LeRobot, and its resume."""

from dataclasses import dataclass

import draccus
import pytest
import torch
from lerobot.optim.schedulers import LRSchedulerConfig, load_scheduler_state, save_scheduler_state

import lerobot_patchwam  # noqa: F401  (registers the schedule)
from lerobot_patchwam.training.schedule import WallClockCosineLR, WallClockCosineSchedulerConfig


@dataclass
class Pipeline:
    scheduler: LRSchedulerConfig | None = None


class Clock:
    def __init__(self, t: float = 100.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


def optimizer(lr: float = 1e-3):
    return torch.optim.AdamW([torch.nn.Parameter(torch.zeros(2))], lr=lr)


def lr_of(scheduler) -> float:
    return scheduler.optimizer.param_groups[0]["lr"]


def test_warms_up_by_updates_then_decays_by_seconds():
    clock = Clock()
    s = WallClockCosineLR(optimizer(), warmup_steps=3, budget_s=60.0, final_ratio=0.1, clock=clock)
    rates = [lr_of(s)]
    for _ in range(3):
        s.optimizer.step()
        s.step()
        rates.append(lr_of(s))
    assert rates == pytest.approx([2.5e-4, 5e-4, 7.5e-4, 1e-3])  # no time passed: the warm-up alone
    clock.t += 30.0  # half the budget: halfway between the rate and its floor
    s.step()
    assert lr_of(s) == pytest.approx(1e-3 * (0.1 + 0.9 * 0.5))
    clock.t += 30.0
    s.step()
    assert lr_of(s) == pytest.approx(1e-4)
    clock.t += 1000.0  # past the budget it stays at the floor
    s.step()
    assert lr_of(s) == pytest.approx(1e-4)


def test_scales_every_parameter_group():
    a, b = torch.nn.Parameter(torch.zeros(1)), torch.nn.Parameter(torch.zeros(1))
    opt = torch.optim.Adam([{"params": [a], "lr": 1e-3}, {"params": [b], "lr": 1e-5}])
    clock = Clock()
    s = WallClockCosineLR(opt, warmup_steps=0, budget_s=10.0, final_ratio=0.0, clock=clock)
    clock.t += 5.0
    opt.step()
    s.step()
    assert [g["lr"] for g in opt.param_groups] == pytest.approx([5e-4, 5e-6])


def test_registered_with_lerobot_and_parsed_from_the_command_line():
    cls = LRSchedulerConfig.get_choice_class("wall_clock_cosine")
    assert cls is WallClockCosineSchedulerConfig
    cfg = draccus.parse(  # as lerobot-train parses --scheduler.*
        Pipeline,
        args=[
            "--scheduler.type=wall_clock_cosine",
            "--scheduler.num_warmup_steps=50",
            "--scheduler.budget_s=600",
        ],
    ).scheduler
    assert (cfg.num_warmup_steps, cfg.budget_s, cfg.final_ratio) == (50, 600.0, 0.0)
    assert isinstance(cfg.build(optimizer(), num_training_steps=10_000_000), WallClockCosineLR)


@pytest.mark.parametrize("field, value", [("budget_s", 0.0), ("final_ratio", 1.5), ("num_warmup_steps", -1)])
def test_bad_values_are_refused_by_name(field, value):
    with pytest.raises(ValueError, match=f"--scheduler.{field}"):
        WallClockCosineSchedulerConfig(**{field: value})


def test_resume_continues_the_clock_where_the_saved_run_stopped(tmp_path):
    first = Clock(100.0)
    s = WallClockCosineLR(optimizer(), warmup_steps=0, budget_s=100.0, final_ratio=0.0, clock=first)
    first.t += 40.0
    for _ in range(5):
        s.optimizer.step()
        s.step()
    save_scheduler_state(s, tmp_path)  # LeRobot's own checkpoint writer (JSON)

    second = Clock(9_000.0)  # another process: its clock starts elsewhere
    resumed = WallClockCosineLR(optimizer(), warmup_steps=0, budget_s=100.0, final_ratio=0.0, clock=second)
    load_scheduler_state(resumed, tmp_path)
    assert resumed.last_epoch == 5
    assert resumed.elapsed_s() == pytest.approx(40.0)
    second.t += 10.0
    resumed.step()
    assert lr_of(resumed) == pytest.approx(1e-3 * 0.5 * (1 + torch.cos(torch.tensor(0.5 * torch.pi)).item()))

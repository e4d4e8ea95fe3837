"""The tasks ``patchwam-record`` knows: MetaWorld's 50 tasks, its MT10 set, the Fetch tasks, and
LIBERO-Object's ten (``libero_object/N``, or ``libero_object`` for all; LIBERO's environment only,
``make libero``)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

FETCH_TASKS = ("FetchReach", "FetchPush", "FetchPickAndPlace")
# MetaWorld's MT10 benchmark (Yu et al., 2019), in its order; `--task mt10` names all ten.
MT10_TASKS = (
    "reach-v3",
    "push-v3",
    "pick-place-v3",
    "door-open-v3",
    "drawer-open-v3",
    "drawer-close-v3",
    "button-press-topdown-v3",
    "peg-insert-side-v3",
    "window-open-v3",
    "window-close-v3",
)
LIBERO_OBJECT_TASKS = tuple(f"libero_object/{i}" for i in range(10))
TASK_SETS = {"mt10": MT10_TASKS, "libero_object": LIBERO_OBJECT_TASKS}


@dataclass(frozen=True)
class TaskSpec:
    state_dim: int
    action_dim: int
    fps: int
    max_steps: int


def task_names() -> list[str]:
    from .metaworld import metaworld_tasks

    return [*metaworld_tasks(), *FETCH_TASKS]


def resolve_tasks(task: str | Sequence[str]) -> list[str]:
    """The tasks a ``--task`` value names: one task, a comma-separated list, or a set (``mt10``).

    Each name is checked; a set expands in place; a task named twice is refused."""
    names = task.split(",") if isinstance(task, str) else list(task)
    tasks: list[str] = []
    for name in (n.strip() for n in names):
        if not name:
            continue
        for t in TASK_SETS.get(name.lower(), (name,)):
            check_task(t)
            if t in tasks:
                raise ValueError(f"The task {t!r} is named twice in {task!r}.")
            tasks.append(t)
    if not tasks:
        raise ValueError(f"No task named in {task!r}. {valid_tasks()}")
    return tasks


def valid_tasks() -> str:
    """The sentence an unknown task's error ends with."""
    return (
        f"Valid tasks: {', '.join(task_names())}, or mt10; in LIBERO's environment (make libero) "
        "libero_object or libero_object/N."
    )


def is_libero(task: str) -> bool:
    return task.startswith("libero_")


def check_task(task: str) -> None:
    if is_libero(task):
        from .libero_expert import parse_task

        parse_task(task)
        return
    if task not in FETCH_TASKS and task.removeprefix("metaworld-") not in task_names():
        raise ValueError(f"Unknown task {task!r}. {valid_tasks()}")


def task_spec(task: str) -> TaskSpec:
    """The state and action sizes, frame rate and expert step limit of a task."""
    check_task(task)
    if is_libero(task):
        from .libero_expert import ACTION_DIM, FPS, MAX_STEPS, STATE_DIM

        return TaskSpec(STATE_DIM, ACTION_DIM, FPS, MAX_STEPS)
    return TaskSpec(4, 4, 25, 50) if task in FETCH_TASKS else TaskSpec(4, 4, 80, 200)


def make_expert_env(task: str, image_size: int, **env_kwargs):
    """An env with ``expert_action()`` and LeRobot's observation layout (the cheap-render env the
    ``patchwam_metaworld`` / ``patchwam_fetch`` env types build; ``env_kwargs`` such as
    ``max_episode_steps`` go to it), and its spec."""
    spec = task_spec(task)
    if is_libero(task):
        from .libero_expert import LiberoExpertEnv as Env
    elif task in FETCH_TASKS:
        from .fetch import FetchEnv as Env
    else:
        from .metaworld import CheapMetaworldEnv as Env
    return Env(task, observation_height=image_size, observation_width=image_size, **env_kwargs), spec

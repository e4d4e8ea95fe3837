"""The house: importing the plugin changes nothing and stays light; the layout keeps tools out of the
model; the code passes the project's linter and formatter."""

import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "lerobot_patchwam"


def run_python(code: str, env: dict | None = None) -> str:
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout


@pytest.mark.slow
def test_importing_the_plugin_leaves_the_environment_unchanged():
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    out = run_python(
        "import os\n"
        # what LeRobot itself imports before it discovers plugins (it sets variables of its own)
        "import lerobot.configs, lerobot.envs.configs, lerobot.optim, lerobot.policies\n"
        "before = dict(os.environ)\n"
        "import lerobot_policy_patchwam\n"
        "changed = {k for k in set(before) | set(os.environ) if before.get(k) != os.environ.get(k)}\n"
        "print(sorted(changed))\n",
        env,
    )
    assert out.strip() == "[]"


@pytest.mark.slow
def test_importing_the_plugin_imports_no_model_simulator_or_plotting_code():
    out = run_python(
        "import sys\n"
        "import lerobot.configs, lerobot.envs.configs, lerobot.optim, lerobot.policies\n"
        "before = set(sys.modules)\n"
        "import lerobot_policy_patchwam\n"
        "print(' '.join(sorted(set(sys.modules) - before)))\n"
    )
    added = out.split()
    assert "lerobot_patchwam.patchwam.configuration_patchwam" in added  # the registration itself
    assert "lerobot_patchwam.sim.config_metaworld_robot" in added  # --robot.type=patchwam_metaworld
    heavy = (
        "mujoco",
        "metaworld",
        "gymnasium_robotics",
        "matplotlib",
        "lerobot.datasets",
        "lerobot_patchwam.patchwam.modeling",
        "lerobot_patchwam.core.backbone",
        "lerobot_patchwam.sim.metaworld",
    )
    assert [m for m in added if m.startswith(heavy)] == []


def imported_modules(path: Path) -> set[str]:
    """Absolute names of the modules a file imports (relative imports resolved)."""
    package = ".".join(path.relative_to(ROOT / "src").with_suffix("").parts[:-1])
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = package.rsplit(".", node.level - 1)[0] if node.level else ""
            module = ".".join(p for p in (base, node.module or "") if p)
            names.add(module)
            names.update(f"{module}.{a.name}" for a in node.names)
    return names


@pytest.mark.parametrize("folder", ["core", "patchwam", "patchwam_dual"])
def test_the_model_imports_no_dataset_io_subprocess_or_plotting(folder):
    forbidden = (
        "subprocess",
        "matplotlib",
        "datasets",
        "lerobot.datasets",
        "lerobot_patchwam.data",
        "lerobot_patchwam.sim",
        "lerobot_patchwam.commands",
        "lerobot_patchwam.world_model",
    )
    for path in (PACKAGE / folder).glob("*.py"):
        bad = {m for m in imported_modules(path) if m.startswith(forbidden)}
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


def test_each_policy_type_follows_lerobots_folder_and_file_names():
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors  # noqa: F401

    import lerobot_patchwam  # noqa: F401

    for name in ("patchwam", "patchwam_dual"):
        files = {p.name for p in (PACKAGE / name).glob("*.py")}
        assert {f"configuration_{name}.py", f"modeling_{name}.py", f"processor_{name}.py"} <= files
        assert get_policy_class(name).__module__ == f"lerobot_patchwam.{name}.modeling_{name}"


@pytest.mark.parametrize("command", [["check"], ["format", "--check"]])
def test_ruff(command):
    ruff = shutil.which("ruff", path=str(Path(sys.executable).parent)) or shutil.which("ruff")
    assert ruff, "ruff is installed by the test extra: pip install -e '.[test]'"
    proc = subprocess.run(
        [ruff, *command, "src", "tests", "benchmarks", "examples"], cwd=ROOT, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]

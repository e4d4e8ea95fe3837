"""The documents say what the code does: README.md and docs/*.md name only flags, targets, commands,
modules, configs, files and headings that exist, every configuration field is documented, and the
table of what each preset sets is the preset table. Nothing here runs a command."""

import dataclasses
import re
import tomllib
from importlib.metadata import entry_points
from pathlib import Path

import pytest

from lerobot_patchwam.patchwam.configuration_patchwam import RUN_FIELDS, PatchWAMConfig
from lerobot_patchwam.patchwam_dual.configuration_patchwam_dual import PatchWAMDualConfig
from lerobot_patchwam.presets import PRESETS

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
CONFIGURATION = ROOT / "docs" / "configuration.md"
DOCUMENTS = [README, *sorted((ROOT / "docs").glob("*.md"))]

FIELDS = {f.name for cls in (PatchWAMConfig, PatchWAMDualConfig) for f in dataclasses.fields(cls)}
# LeRobot's own `--policy.*` flags that are not fields: `type` picks the configuration class and
# `path` loads a checkpoint (draccus reads both before the config is built).
POLICY_FLAGS = FIELDS | {"type", "path"}
POLICY_TYPES = {"patchwam", "patchwam_dual"}

FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.S | re.M)
POLICY_FLAG = re.compile(r"--policy\.([a-z_][a-z0-9_]*)")
CONSOLE_COMMAND = re.compile(r"(?<![\w/.-])((?:patchwam|lerobot)-[a-z0-9-]+)")
BENCHMARK_MODULE = re.compile(r"python -m benchmarks\.([a-z_][a-z0-9_]*)")
CONFIG_PATH = re.compile(r"(?<![\w/.-])configs/[\w.*/-]*")
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
HEADING = re.compile(r"^#{1,6}\s+(.+?)\s*$", re.M)


def read(path: Path) -> str:
    return path.read_text()


def bash_commands(text: str) -> list[str]:
    """The command lines of the ```bash blocks, backslash-continued lines joined into one."""
    lines = []
    for lang, body in FENCE.findall(text):
        if lang == "bash":
            lines += [line.strip() for line in re.sub(r"\\\n", " ", body).splitlines() if line.strip()]
    return lines


def prose(text: str) -> str:
    """The text outside fenced blocks (a `#` comment in a block is not a heading)."""
    return FENCE.sub("", text)


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: its text, lower-cased, punctuation dropped, spaces as hyphens."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading).replace("`", "")
    return re.sub(r"[^\w\- ]", "", text.lower()).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    seen: dict[str, int] = {}
    out = set()
    for heading in HEADING.findall(prose(read(path))):
        base = slug(heading)
        n = seen.get(base, 0)
        seen[base] = n + 1
        out.add(base if n == 0 else f"{base}-{n}")
    return out


def makefile_targets() -> set[str]:
    text = read(ROOT / "Makefile")
    return set(re.findall(r"^([A-Za-z0-9_-]+)\s*:(?!=)", text, re.M))


def test_the_readme_is_an_entry_page_that_starts_with_the_two_commands():
    text = read(README)
    assert len(text.splitlines()) <= 180, "README.md is the entry page: move reference text to docs/"
    lang, body = FENCE.search(text).groups()
    commands = [line.split("#")[0].strip() for line in body.splitlines() if line.strip()]
    assert (lang, commands) == ("bash", ["make demo", "make test"])
    assert "## Citation" in text


def test_every_configuration_field_is_documented():
    text = read(CONFIGURATION)
    missing = sorted(
        name for name in FIELDS if f"`{name}`" not in text and not re.search(rf"--policy\.{name}\b", text)
    )
    assert not missing, f"docs/configuration.md does not name these fields: {missing}"


def cell_value(cell: str):
    """A cell of the preset table as the value it shows: `-` for unset, JSON where it parses."""
    cell = cell.strip()
    if cell == "-":
        return None
    code = re.fullmatch(r"`([^`]*)`", cell)
    assert code, f"a preset table cell is not one code span: {cell!r}"
    value = code.group(1)
    try:
        return tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        return value


def test_the_preset_table_is_the_preset_table():
    lines = read(CONFIGURATION).splitlines()
    start = lines.index("| field | `paper` | `cpu-small` | `tiny` |")
    rows = {}
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        name, *cells = (c.strip() for c in line.strip("|").split("|"))
        rows[name.strip("`")] = [cell_value(c) for c in cells]
    presets = ["paper", "cpu-small", "tiny"]
    assert set(rows) == {key for p in presets for key in PRESETS[p]}
    for name, values in rows.items():
        expected = [PRESETS[p].get(name) for p in presets]
        expected = [list(v) if isinstance(v, tuple) else v for v in expected]
        assert values == expected, f"`{name}`: the table says {values}, presets.py {expected}"


def test_the_listed_checkpoint_fields_are_those_that_may_change():
    text = read(CONFIGURATION)
    paragraph = re.search(r"\(`RUN_FIELDS` in `configuration_patchwam\.py`\)(.*?)\n\n", text, re.S)
    assert paragraph, "docs/configuration.md no longer lists the fields that may change on a checkpoint"
    listed = set(re.findall(r"`([a-z_]+)`", paragraph.group(1)))
    assert listed == set(RUN_FIELDS)


def test_every_policy_flag_names_a_field():
    wrong = []
    for doc in DOCUMENTS:
        lines = bash_commands(read(doc)) + ([read(doc)] if doc == CONFIGURATION else [])
        for line in lines:
            wrong += [(doc.name, f) for f in POLICY_FLAG.findall(line) if f not in POLICY_FLAGS]
            wrong += [
                (doc.name, t) for t in re.findall(r"--policy\.type=(\w+)", line) if t not in POLICY_TYPES
            ]
            wrong += [
                (doc.name, p) for p in re.findall(r"--policy\.preset=([\w-]+)", line) if p not in PRESETS
            ]
    assert not wrong


def test_every_make_target_is_in_the_makefile():
    targets = makefile_targets()
    named = []
    for doc in DOCUMENTS:
        text = read(doc)
        named += [
            (doc.name, m) for line in bash_commands(text) for m in re.findall(r"^make\s+([\w-]+)", line)
        ]
        named += [(doc.name, m) for m in re.findall(r"`make ([\w-]+)`", prose(text))]
    assert {m for _, m in named} >= {"demo", "test", "test-fast"}
    missing = [(doc, m) for doc, m in named if m not in targets]
    assert not missing, f"make targets missing from the Makefile: {missing}"


def test_every_console_command_is_installed_by_a_package():
    ours = set(tomllib.loads(read(ROOT / "pyproject.toml"))["project"]["scripts"])
    lerobot = {e.name for e in entry_points(group="console_scripts") if e.name.startswith("lerobot-")}
    named = {
        (doc.name, c)
        for doc in DOCUMENTS
        for line in bash_commands(read(doc))
        for c in CONSOLE_COMMAND.findall(line)
    }
    assert {c for _, c in named} >= {"patchwam-record", "lerobot-train", "lerobot-eval"}
    unknown = sorted(
        (doc, c) for doc, c in named if c not in ours and not (c.startswith("lerobot-") and c in lerobot)
    )
    assert not unknown, f"commands that no package installs: {unknown}"


def test_every_benchmark_module_exists():
    named = {(doc.name, m) for doc in DOCUMENTS for m in BENCHMARK_MODULE.findall(read(doc))}
    assert named
    missing = sorted((doc, m) for doc, m in named if not (ROOT / "benchmarks" / f"{m}.py").is_file())
    assert not missing, f"no such benchmarks/NAME.py: {missing}"


def test_every_configs_path_exists():
    named = {(doc.name, p.rstrip(".")) for doc in DOCUMENTS for p in CONFIG_PATH.findall(read(doc))}
    assert named
    missing = sorted((doc, p) for doc, p in named if not list(ROOT.glob(p.rstrip("/"))))
    assert not missing, f"no such configs: {missing}"


def relative_links(doc: Path) -> list[tuple[Path, str]]:
    """(the file a relative link points to, its anchor or "") for every link of ``doc``."""
    out = []
    for target in LINK.findall(prose(read(doc))):
        if re.match(r"[a-z][a-z0-9+.-]*:", target):  # https:, mailto:
            continue
        path, _, anchor = target.partition("#")
        out.append(((doc.parent / path).resolve() if path else doc, anchor))
    return out


@pytest.mark.parametrize("doc", DOCUMENTS, ids=lambda p: p.name)
def test_every_relative_link_names_a_file_that_exists(doc):
    missing = sorted({str(path.relative_to(ROOT)) for path, _ in relative_links(doc) if not path.exists()})
    assert not missing


@pytest.mark.parametrize("doc", DOCUMENTS, ids=lambda p: p.name)
def test_every_anchor_names_a_heading(doc):
    wrong = sorted(
        f"{path.relative_to(ROOT)}#{anchor}"
        for path, anchor in relative_links(doc)
        if anchor and path.suffix == ".md" and path.is_file() and anchor not in anchors(path)
    )
    assert not wrong, f"links to headings that are not there: {wrong}"


def test_the_package_map_names_real_places():
    text = read(README)
    section = text.split("## The map of the package", 1)[1].split("\n## ", 1)[0]
    checked = 0
    for subsection in section.split("\n### ")[1:]:
        heading = subsection.splitlines()[0]
        base = ROOT / "src" / "lerobot_patchwam" if "src/lerobot_patchwam/" in heading else ROOT
        for place, what in re.findall(r"^\| `([^`]+)` \| (.*) \|$", subsection, re.M):
            assert (base / place).exists(), f"the map names {place} under {base.relative_to(ROOT)}"
            if place.endswith("/"):
                for name in re.findall(r"`([\w/]+\.(?:py|sh))`", what):
                    assert (base / place / name).is_file(), f"the map names {place}{name}"
            checked += 1
    assert checked >= 15

"""Folders written whole or not at all: replacing one never loses the old copy, even when interrupted."""

import os
import subprocess
import sys
import textwrap

import pytest

from lerobot_patchwam.data import atomic
from lerobot_patchwam.data.atomic import atomic_folder, remove_stale_partials


def write(folder, text):
    folder.mkdir()
    (folder / "data.txt").write_text(text)


def test_replacement_swaps_in_the_new_folder_and_leaves_no_staging(tmp_path):
    target = tmp_path / "ds"
    write(target, "old")
    with atomic_folder(target, overwrite=True) as staging:
        write(staging, "new")
    assert (target / "data.txt").read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


def test_an_existing_folder_is_refused_without_overwrite(tmp_path):
    write(tmp_path / "ds", "old")
    with pytest.raises(FileExistsError, match="overwrite"), atomic_folder(tmp_path / "ds"):
        pass


def test_an_interrupt_while_writing_leaves_the_old_folder_intact(tmp_path):
    target = tmp_path / "ds"
    write(target, "old")
    with pytest.raises(KeyboardInterrupt), atomic_folder(target, overwrite=True) as staging:
        write(staging, "half")
        raise KeyboardInterrupt
    assert (target / "data.txt").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


def test_an_interrupt_during_the_swap_puts_the_old_folder_back(tmp_path, monkeypatch):
    target = tmp_path / "ds"
    write(target, "old")
    real_rename = type(target).rename

    def rename(self, dest):
        if self.name == "content":  # the old folder has been moved aside; the new one is next
            raise KeyboardInterrupt
        return real_rename(self, dest)

    monkeypatch.setattr(type(target), "rename", rename)
    with pytest.raises(KeyboardInterrupt), atomic_folder(target, overwrite=True) as staging:
        write(staging, "new")
    assert (target / "data.txt").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


@pytest.mark.slow
def test_a_killed_write_is_cleaned_up_by_the_next_one_and_its_old_folder_restored(tmp_path):
    """``kill -9`` skips every cleanup: here the writer dies between moving the old folder aside
    and moving the new one in, the worst moment."""
    target = tmp_path / "ds"
    write(target, "old")
    script = textwrap.dedent(f"""
        import os, signal
        from pathlib import Path
        import lerobot_patchwam.data.atomic as atomic
        real = Path.rename
        def rename(self, dest):
            if self.name == "content":
                os.kill(os.getpid(), signal.SIGKILL)
            return real(self, dest)
        Path.rename = rename
        with atomic.atomic_folder({str(target)!r}, overwrite=True) as staging:
            staging.mkdir()
            (staging / "data.txt").write_text("new")
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True)
    assert proc.returncode == -9
    assert not target.exists() and len(list(tmp_path.glob(".ds.partial-*"))) == 1
    removed = remove_stale_partials(target)
    assert len(removed) == 1 and (target / "data.txt").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


def test_the_staging_folder_of_a_running_write_is_left_alone(tmp_path):
    target = tmp_path / "ds"
    with atomic_folder(target) as staging:
        write(staging, "new")
        assert remove_stale_partials(target) == []  # this process is alive: the folder is in use
        assert staging.exists()
    assert (target / "data.txt").read_text() == "new"


def test_a_stale_partial_is_reported_when_the_next_write_starts(tmp_path, caplog):
    target = tmp_path / "ds"
    stale = tmp_path / f".ds{atomic.PARTIAL_MARKER}dead"
    stale.mkdir()
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True
    )
    (stale / atomic.OWNER_FILE).write_text(dead.stdout.strip())
    with atomic_folder(target) as staging:
        write(staging, "new")
    assert not stale.exists() and "interrupted write" in caplog.text
    assert os.listdir(tmp_path) == ["ds"]

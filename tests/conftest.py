import atexit
import os
import shutil
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
sys.path.insert(0, str(Path(__file__).parent))

# One temporary folder for the whole run, removed at its end: LeRobot leaves a file in the temporary
# directory each time it loads a policy config (`PreTrainedConfig.from_pretrained`), and the CLIs the
# tests start inherit TMPDIR, so nothing of a test run stays behind in /tmp (the disk is shared with CI).
_RUN_TMP = tempfile.mkdtemp(prefix="patchwam-tests-")
os.environ["TMPDIR"] = tempfile.tempdir = _RUN_TMP
atexit.register(shutil.rmtree, _RUN_TMP, ignore_errors=True)

import torch  # noqa: E402  (after OMP_NUM_THREADS is set)

torch.set_num_threads(1)


import pytest  # noqa: E402


@pytest.fixture(autouse=True)
def _restore_attention_backend():
    """diffusers' ``set_attention_backend`` also sets the process-wide default backend, which every
    model built later in the run would inherit: restore it after each test."""
    from diffusers.models.attention_dispatch import _AttentionBackendRegistry

    before = _AttentionBackendRegistry.get_active_backend()[0]
    yield
    _AttentionBackendRegistry.set_active_backend(before)

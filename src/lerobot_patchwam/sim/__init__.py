"""What PatchWAM needs to make its own demonstration data in a simulator.

MuJoCo renders off-screen here; without a display EGL is the working backend, so it is the default
unless ``MUJOCO_GL`` is already set.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

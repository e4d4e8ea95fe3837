"""What PatchWAM needs to make its own demonstration data in a simulator.

MuJoCo renders off-screen here; without a display EGL is the working backend, so it is the default
unless ``MUJOCO_GL`` is already set.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")


def make_cheap(model) -> None:
    """Turn off what makes MuJoCo's software rendering slow (shadows, multisampling, reflections);
    the scene's geometry is unchanged."""
    model.light_castshadow[:] = 0
    model.vis.quality.offsamples = 0
    model.mat_reflectance[:] = 0

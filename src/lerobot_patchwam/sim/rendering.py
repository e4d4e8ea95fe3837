"""Off-screen MuJoCo rendering for the simulators this package creates, and the ``sim`` extra's check.

MuJoCo picks its OpenGL backend from ``MUJOCO_GL`` when it is first imported; without a display only
EGL (or OSMesa) works. :func:`prepare_offscreen_rendering` sets ``MUJOCO_GL=egl`` when it is unset
and there is no display, and is called by the modules that create this package's renderers, just
before they import MuJoCo; importing the plugin itself changes nothing.
"""

from __future__ import annotations

import importlib.util
import os

SIM_EXTRA_HINT = "pip install 'lerobot_policy_patchwam[sim]'"


def require_simulator(module: str, what: str) -> None:
    """Raise an ``ImportError`` naming the install command when a simulator package is missing."""
    if importlib.util.find_spec(module) is None:
        raise ImportError(
            f"{what} needs the `{module}` package, which is not installed. Install it with: {SIM_EXTRA_HINT}"
        )


def prepare_offscreen_rendering() -> None:
    """``MUJOCO_GL=egl`` unless it is set already or a display is there (a user's choice wins)."""
    if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
        os.environ["MUJOCO_GL"] = "egl"


def make_cheap(model) -> None:
    """Turn off what makes MuJoCo's software rendering slow (shadows, multisampling, reflections);
    the scene's geometry is unchanged."""
    model.light_castshadow[:] = 0
    model.vis.quality.offsamples = 0
    model.mat_reflectance[:] = 0


class NamedCameras:
    """The named cameras of a MuJoCo model rendered at one size, as MuJoCo renders them (the same
    orientation as gymnasium's renderer gives); one ``mujoco.Renderer`` per camera, made at its
    first frame."""

    def __init__(self, height: int, width: int):
        self.height, self.width = height, width
        self._renderers: dict = {}

    def render(self, model, data, name: str):
        import mujoco

        renderer = self._renderers.get(name)
        if renderer is None:
            renderer = self._renderers[name] = mujoco.Renderer(model, self.height, self.width)
        renderer.update_scene(data, camera=name)
        return renderer.render().copy()

    def close(self) -> None:
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()


def parse_cameras(cameras: str, known: tuple[str, ...], simulator: str) -> tuple[str, ...]:
    """``"corner2,gripperPOV"`` -> the camera names, each checked against ``known``; ``""`` -> ``()``
    (the env's one default camera)."""
    names = tuple(c.strip() for c in cameras.split(",") if c.strip())
    unknown = [c for c in names if c not in known]
    if unknown or len(set(names)) != len(names):
        problem = f"unknown {', '.join(unknown)}" if unknown else "a camera named twice"
        raise ValueError(f"`cameras` {cameras!r}: {problem}. {simulator}'s cameras: {', '.join(known)}.")
    return names

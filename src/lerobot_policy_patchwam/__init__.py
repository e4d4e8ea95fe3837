"""Imported by LeRobot's plugin discovery (distributions named ``lerobot_policy_*``)."""

import lerobot_patchwam  # noqa: F401  (registers the PatchWAM policy types)

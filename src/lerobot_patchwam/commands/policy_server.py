"""``patchwam-policy-server``: LeRobot's async-inference policy server, with PatchWAM's policy types.

    patchwam-policy-server --host=0.0.0.0 --port=8080 --fps=80 \\
        --rename_map='{"observation.images.corner2": "observation.image"}'

It takes LeRobot's flags (``PolicyServerConfig``: ``--host``, ``--port``, ``--fps``,
``--inference_latency``, ``--obs_queue_timeout``) and runs LeRobot's own ``PolicyServer``; LeRobot's
``RobotClient`` (``python -m lerobot.async_inference.robot_client --policy_type=patchwam ...``)
connects to it unchanged. The server writes its log to ``./logs``.

Two gaps of LeRobot's server are filled here; ``serve`` repeats LeRobot's eight lines of gRPC setup
to build the server below from the extended config:

- it accepts only the policy types of a fixed list, ``SUPPORTED_POLICIES`` (``constants.py``),
  which the server module imports by name (``from .constants import SUPPORTED_POLICIES``), so both
  names are bound to one list object: :func:`allow_patchwam_policies` extends that object in place,
  and the check the server makes on each client's policy instructions then lets ``patchwam`` and
  ``patchwam_dual`` through.
- ``--rename_map`` (robot key -> policy key, as ``lerobot-rollout``'s): LeRobot's client has no
  rename map to send (``RemotePolicyConfig.rename_map`` exists, but ``RobotClientConfig`` never sets
  it), and the server resizes each camera frame to the policy's image feature of the *robot's* key,
  before any renaming. The renaming server gives every client this map and looks the
  image features up through it, so a checkpoint trained on ``patchwam-record`` data
  (``observation.image``) runs on a robot whose camera is ``observation.images.corner2``. Without a
  map that fits, the client's policy instructions are refused with the map to pass, where LeRobot's
  server would log one failed inference per observation and the client would wait for actions.
"""

import logging
import pickle  # nosec: LeRobot's own transport, which unpickles the same bytes
from concurrent import futures
from dataclasses import asdict, dataclass, field
from pprint import pformat

import draccus
from lerobot.async_inference.configs import PolicyServerConfig
from lerobot.utils.constants import OBS_IMAGES

PATCHWAM_POLICY_TYPES = ("patchwam", "patchwam_dual")


def allow_patchwam_policies() -> list[str]:
    """Add PatchWAM's policy types to the list LeRobot's policy server checks (in place); returns it."""
    from lerobot.async_inference import policy_server

    supported = policy_server.SUPPORTED_POLICIES  # the object `constants.SUPPORTED_POLICIES` names too
    supported.extend(t for t in PATCHWAM_POLICY_TYPES if t not in supported)
    return supported


@dataclass
class PatchWAMPolicyServerConfig(PolicyServerConfig):
    """LeRobot's ``PolicyServerConfig`` and the rename map its client cannot send."""

    # Robot observation keys -> the policy's, applied to every client that sends none (for example
    # `{"observation.images.corner2": "observation.image"}` for a checkpoint trained on
    # `patchwam-record` data, on `--robot.type=patchwam_metaworld`). Default: no renaming.
    rename_map: dict[str, str] = field(default_factory=dict)


def renaming_policy_server_class():
    """:class:`RenamingPolicyServer`, built on first use: importing LeRobot's server module creates
    ``./logs`` (its logger is made when the class is defined), which only the running server should."""
    from lerobot.async_inference.helpers import RemotePolicyConfig
    from lerobot.async_inference.policy_server import PolicyServer
    from lerobot.transport import services_pb2

    class RenamingPolicyServer(PolicyServer):
        """LeRobot's ``PolicyServer``, renaming the robot's observation keys to the policy's."""

        def __init__(self, config: PolicyServerConfig):
            super().__init__(config)
            self.rename_map: dict[str, str] = dict(getattr(config, "rename_map", {}))

        def SendPolicyInstructions(self, request, context):  # gRPC's method name
            specs = pickle.loads(request.data)  # nosec: as LeRobot's server does
            if not isinstance(specs, RemotePolicyConfig):
                return super().SendPolicyInstructions(request, context)  # LeRobot's refusal
            specs.rename_map = dict(specs.rename_map or getattr(self.config, "rename_map", {}))
            self.rename_map = specs.rename_map
            reply = super().SendPolicyInstructions(
                services_pb2.PolicySetup(data=pickle.dumps(specs)), context
            )
            self._check_cameras(specs)
            return reply

        def _check_cameras(self, specs: RemotePolicyConfig) -> None:
            """Refuse a client whose cameras, renamed, do not give every camera of the policy."""
            if self.policy is None:
                return
            robot = sorted(k for k in specs.lerobot_features if k.startswith(OBS_IMAGES))
            missing = sorted(
                set(self.policy.config.image_features) - {self.rename_map.get(k, k) for k in robot}
            )
            if missing:
                self.policy = None  # no inference for this client
                example = f'{{"{robot[0]}": "{missing[0]}"}}' if robot else None
                fix = f": start patchwam-policy-server with --rename_map='{example}'" if example else ""
                raise ValueError(f"The robot's cameras {robot} do not give the policy's {missing}{fix}.")

        @property
        def policy_image_features(self):
            """The policy's image features, also under the robot's keys that map to them (LeRobot's
            server looks them up by the robot's key)."""
            features = dict(self.policy.config.image_features)
            for robot_key, policy_key in self.rename_map.items():
                if policy_key in features:
                    features[robot_key] = features[policy_key]
            return features

    return RenamingPolicyServer


@draccus.wrap()
def serve(cfg: PatchWAMPolicyServerConfig) -> None:
    """LeRobot's ``serve`` (``lerobot.async_inference.policy_server``) with the renaming server."""
    import grpc
    from lerobot.transport import services_pb2_grpc

    logging.info(pformat(asdict(cfg)))
    policy_server = renaming_policy_server_class()(cfg)
    server = grpc.server(futures.ThreadPoolExecutor(max_workers=4))
    services_pb2_grpc.add_AsyncInferenceServicer_to_server(policy_server, server)
    server.add_insecure_port(f"{cfg.host}:{cfg.port}")
    policy_server.logger.info(f"PolicyServer started on {cfg.host}:{cfg.port}")
    server.start()
    server.wait_for_termination()
    policy_server.logger.info("Server terminated")


def main() -> None:
    from lerobot.utils.import_utils import register_third_party_plugins

    register_third_party_plugins()  # LeRobot's plugin discovery: registers PatchWAM's types, and others'
    allow_patchwam_policies()
    serve()


if __name__ == "__main__":
    main()

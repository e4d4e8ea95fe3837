"""How datasets are opened and written: local LeRobotDatasets opened without probing a video decoder,
written whole or not at all."""

"""The MuJoCo pick-and-pack cell: scene, robot, suction, episodes, sweeps, video, CLI."""

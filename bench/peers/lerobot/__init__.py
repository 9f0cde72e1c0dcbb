"""The LeRobot peer baseline: LeRobot's ACT and Diffusion Policy beside our rows (its venv: make peers)."""

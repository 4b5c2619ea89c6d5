"""Teleoperation: hand sources, retargeting, recording, demo files, replay and analysis."""

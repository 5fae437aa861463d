"""Trajectories: synthetic quadcopter maneuvers and rough trajectories from real logs."""

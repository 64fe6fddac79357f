"""Estimators, controllers, Riccati solvers, ROS nodes and the `mems` command line."""

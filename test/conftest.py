"""Shared test set-up: the test folder's helpers importable from test/core, test/ros, test/system."""
